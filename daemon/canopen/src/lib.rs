//! CANopen CiA 301/402 sans-I/O: frame codecs and state machines, time passed in.
