//! The sizes every fixed-layout sample and every scenario is bounded by.

/// The most aircraft a scenario may have.
pub const MAX_VEHICLES: usize = 16;

/// The longest prediction horizon (steps) a scenario may ask for; far beyond what a real-time QP
/// at 10 Hz can carry, so it only stops absurd values from reaching the solver.
pub const MAX_HORIZON: usize = 200;
