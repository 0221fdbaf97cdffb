//! IPC messages (placeholder).
