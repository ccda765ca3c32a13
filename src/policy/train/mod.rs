//! Training (being built).
