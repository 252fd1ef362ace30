//! The outer loop of the formation stack: model predictive control for trajectory tracking,
//! formation keeping and collision and obstacle avoidance.
//!
//! Not built yet: issue 3 fills this crate (guidance model, formation geometry, QP assembly and the
//! clarabel solver). It holds no code until then, so that nothing pretends to plan.
