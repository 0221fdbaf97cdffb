//! The typed, validated deployment file and the real-time set-up helpers.
