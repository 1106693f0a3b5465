//! Box2D tasks (Gymnasium's `box2d` family) on real Box2D through `wrapped2d`.
//!
//! A Box2D world cannot be copied, so snapshots record the RNG state at the last reset
//! and the actions since; [`Env::restore`](crate::Env::restore) rebuilds the world and
//! replays them (cost: one step per step of the episode so far). Box2D is
//! deterministic, so the replay reproduces the state bit for bit.

mod lunar_lander;

pub use lunar_lander::LunarLander;
