//! CAN bus abstraction and backends.
