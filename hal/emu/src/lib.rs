//! Emulated steering hardware.
