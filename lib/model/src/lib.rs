//! The fixed-wing aircraft model of the formation stack (Beard & McLain's Aerosonde): the 13-state
//! rigid body, aerodynamics with a flat-plate blend past stall, the motor and propeller, air data,
//! and the trim solver and numerical linearisation built on them.
//!
//! It owns the equations, nothing that steps them in time against a clock: the plant
//! (`plant`) integrates them for the simulator, and the autopilot's gain design (`autopilot`)
//! trims and linearises them. Pure: no IO, no clock, no IPC.
//!
//! Where to look: lift and drag in [`aero`], thrust in [`propulsion`], airspeed, alpha, beta and
//! course in [`air_data`] (and only there), the equations of motion in [`rigid_body`], the sum of
//! forces and moments in [`forces`], trim in [`mod@trim`], A/B matrices and transfer functions in
//! [`linear`].
//!
//! ```
//! use aircraft_model::{TrimRequest, trim};
//! use shared::AircraftParams;
//!
//! // Straight and level at 25 m/s.
//! let t = trim(&AircraftParams::aerosonde(), &TrimRequest::level(25.0)).unwrap();
//! assert!((t.alpha_rad.to_degrees() - 2.871).abs() < 1e-3);
//! assert!((t.command.throttle - 0.6768).abs() < 1e-4);
//! ```

pub mod aero;
pub mod air_data;
pub mod envelope;
pub mod forces;
pub mod linear;
pub mod propulsion;
pub mod rigid_body;
pub mod state;
pub mod trim;

pub use air_data::{AirData, WindSample};
pub use state::{EulerAngles, RigidBodyState};
pub use trim::{Trim, TrimError, TrimRequest, trim};
