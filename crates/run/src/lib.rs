//! # probrl-run
//!
//! The run infrastructure that every training loop of probrl shares — the agents'
//! and the dissertation experiments' alike.
//!
//! * [`golden`]: golden runs — short seeded runs whose metrics are committed and
//!   compared exactly, so that any change of a result is seen and deliberate.

pub mod golden;
