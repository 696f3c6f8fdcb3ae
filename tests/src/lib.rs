//! Helpers shared by the rig's multi-process integration tests.
