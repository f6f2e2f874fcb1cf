//! Scripted experts: ports of the Python packages' policies.

pub mod metaworld;
