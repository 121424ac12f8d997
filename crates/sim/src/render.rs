//! Fluoroscopy-like renderer (being written).
