//! The float32 phase lock (placeholder until implemented).
