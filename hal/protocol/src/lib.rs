//! The rig's CAN protocol (see rig-config/dbc/rig.dbc and docs/can-protocol.md).
#![cfg_attr(not(test), no_std)]
