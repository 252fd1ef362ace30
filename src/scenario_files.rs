//! Where scenarios come from: see [`shared::shipped`], which every process of the stack shares.

pub use shared::shipped::*;
