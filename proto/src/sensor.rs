//! Sensor scan and the shared encoder (see DESIGN section 5).
