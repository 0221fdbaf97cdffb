//! Pure motion maths: DH kinematics, damped least-squares IK and the hybrid force/position law.
