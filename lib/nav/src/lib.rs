//! Navigation: what the aircraft measures and what it makes of it, for a sensor suite described
//! by [`shared::sensors::SensorSpec`] (a scenario's `[sensors]`).
//!
//! - [`sensors`]: the sensors themselves, sampling the true state with seeded noise, biases,
//!   rates, latency and outages ([`Sensors`]);
//! - [`ekf`]: the navigation filter, an extended Kalman filter of position, velocity, attitude
//!   and gyro biases driven by the IMU and corrected by GNSS, barometer and magnetometer
//!   ([`NavEkf`]);
//! - [`navigator`]: the two together as one aircraft's navigation unit, turning its truth into
//!   the [`shared::VehicleState`] its autopilot and the MPC fly on, with the estimate's health
//!   ([`Navigator`]).
//!
//! Pure: no IO, no clock; time is given. The same seed gives the same measurements and the
//! same estimates, bit for bit.

pub mod ekf;
pub mod navigator;
pub mod sensors;

pub use ekf::NavEkf;
pub use navigator::{NavHealth, Navigator};
pub use sensors::{GnssFix, Measurements, Sensors, Truth};
