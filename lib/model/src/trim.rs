//! Trim: the state and controls at which the aircraft flies a steady straight line or a steady
//! coordinated turn at a given airspeed and flight-path angle, in still air (Beard & McLain
//! chapter 5.3).
//!
//! At trim every state derivative is zero except the position's and, in a turn, the heading's,
//! which turns at psi_dot = Va cos(gamma) / R. The sideslip is fixed at zero (a coordinated turn,
//! which the autopilot's yaw damper flies), which leaves seven unknowns: alpha, roll, pitch and
//! the four controls. They are found by Newton's method with a numerical Jacobian and a
//! backtracking line search on seven equations: u_dot = v_dot = w_dot = p_dot = q_dot = r_dot = 0
//! and h_dot = Va sin(gamma). The body rates follow from the turn rate and the attitude
//! (p, q, r) = psi_dot (-sin theta, sin phi cos theta, cos phi cos theta), so roll and pitch are
//! steady by construction.
//!
//! A request the aircraft cannot fly (throttle or a surface beyond its limit, an angle of attack
//! past stall) is refused with the reason rather than answered with an unflyable trim.

use crate::aero::stall_blend;
use crate::air_data::WindSample;
use crate::forces::forces_moments;
use crate::rigid_body::{MassProperties, derivatives};
use crate::state::{EulerAngles, RigidBodyState};
use nalgebra::{SMatrix, SVector, Vector3};
use serde::Serialize;
use shared::{ActuatorCommand, AircraftParams};
use thiserror::Error;

/// What to trim for.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrimRequest {
    /// Airspeed Va (m/s), > 0.
    pub airspeed_mps: f64,
    /// Flight-path angle gamma (rad), positive climbing.
    pub flight_path_rad: f64,
    /// Turn radius (m): `None` for straight flight, positive for a right (clockwise seen from
    /// above) turn, negative for a left turn.
    pub turn_radius_m: Option<f64>,
}

impl TrimRequest {
    /// Straight and level at `airspeed_mps`.
    pub fn level(airspeed_mps: f64) -> Self {
        Self {
            airspeed_mps,
            flight_path_rad: 0.0,
            turn_radius_m: None,
        }
    }

    /// Heading rate psi_dot = Va cos(gamma) / R of the request (rad/s), 0 when straight.
    pub fn turn_rate_rps(&self) -> f64 {
        match self.turn_radius_m {
            Some(r) => self.airspeed_mps * self.flight_path_rad.cos() / r,
            None => 0.0,
        }
    }
}

/// A trimmed flight condition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trim {
    /// What was asked for.
    pub request: TrimRequest,
    /// Angle of attack (rad).
    pub alpha_rad: f64,
    /// Sideslip (rad); zero by construction (coordinated flight).
    pub beta_rad: f64,
    /// Roll and pitch (yaw is 0: trim is the same for every heading).
    pub euler: EulerAngles,
    /// The trimmed state, at the origin, heading north.
    pub state: RigidBodyState,
    /// The trimmed controls.
    pub command: ActuatorCommand,
    /// Norm of the derivatives that trim makes zero: (u, v, w, p, q, r)_dot, the roll and pitch
    /// rates, the heading rate minus the requested one and h_dot minus Va sin(gamma).
    pub residual: f64,
    /// Newton iterations taken.
    pub iterations: usize,
}

/// A limit that a trim would need to exceed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrimLimit {
    /// Throttle outside [0, 1].
    Throttle,
    /// Elevator beyond its deflection limit.
    Elevator,
    /// Aileron beyond its deflection limit.
    Aileron,
    /// Rudder beyond its deflection limit.
    Rudder,
}

impl std::fmt::Display for TrimLimit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            TrimLimit::Throttle => "throttle",
            TrimLimit::Elevator => "elevator",
            TrimLimit::Aileron => "aileron",
            TrimLimit::Rudder => "rudder",
        })
    }
}

/// Why no trim was found.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TrimError {
    /// The aircraft parameters are not physical.
    #[error("aircraft parameters: {0}")]
    Params(#[from] shared::ParamsError),
    /// Airspeed not a positive finite number.
    #[error("airspeed must be a finite number > 0 m/s, got {0}")]
    BadAirspeed(f64),
    /// Flight-path angle not finite or not within +-90 deg.
    #[error("flight-path angle must be finite and within +-90 deg, got {0} rad")]
    BadFlightPath(f64),
    /// Turn radius zero or not finite.
    #[error("turn radius must be a finite non-zero number of metres, got {0}")]
    BadRadius(f64),
    /// Newton's method did not reach a solution.
    #[error("trim did not converge: residual {residual:.3e} after {iterations} iterations")]
    NotConverged {
        /// Residual norm at the end.
        residual: f64,
        /// Iterations taken.
        iterations: usize,
    },
    /// The solution needs more than an actuator can give.
    #[error("the aircraft cannot fly this: it needs {limit} {value:.4}, beyond its limit {max:.4}")]
    BeyondLimit {
        /// The actuator.
        limit: TrimLimit,
        /// The value trim needs (rad, or throttle fraction).
        value: f64,
        /// The limit (rad, or throttle 1 or 0).
        max: f64,
    },
    /// The wing cannot give the lift the flight needs before it stalls (a turn too tight, or a
    /// speed too low).
    #[error(
        "the aircraft cannot fly this: it needs lift coefficient {lift_coefficient:.2} \
         (load factor {load_factor:.2}), the wing gives at most {max_lift_coefficient:.2} before \
         the stall"
    )]
    NeedsTooMuchLift {
        /// Lift coefficient the flight needs.
        lift_coefficient: f64,
        /// Largest lift coefficient below the stall.
        max_lift_coefficient: f64,
        /// Load factor of the turn, 1 / cos(bank).
        load_factor: f64,
    },
    /// The solution lies at or past the stall.
    #[error(
        "the aircraft cannot fly this: it needs angle of attack {alpha_deg:.1} deg, past the stall"
    )]
    Stalled {
        /// Angle of attack needed (deg).
        alpha_deg: f64,
    },
}

const UNKNOWNS: usize = 7;
type Unknowns = SVector<f64, UNKNOWNS>;

/// Convergence threshold on the equation residual (mixed units: m/s^2, rad/s^2, m/s).
const TOLERANCE: f64 = 1e-11;
const MAX_ITERATIONS: usize = 100;
/// The lift blend sigma(alpha) above which the wing counts as stalled: the linear lift model, on
/// which the flyable envelope rests, no longer holds.
const STALL_BLEND_LIMIT: f64 = 0.01;

/// The state and controls of unknowns `z` = (alpha, phi, theta, delta_e, delta_a, delta_r,
/// delta_t) for `request`.
fn candidate(request: &TrimRequest, z: &Unknowns) -> (RigidBodyState, ActuatorCommand) {
    let va = request.airspeed_mps;
    let (alpha, phi, theta) = (z[0], z[1], z[2]);
    let turn_rate = request.turn_rate_rps();
    let euler = EulerAngles {
        roll_rad: phi,
        pitch_rad: theta,
        yaw_rad: 0.0,
    };
    let state = RigidBodyState {
        position_ned_m: Vector3::zeros(),
        velocity_body_mps: Vector3::new(va * alpha.cos(), 0.0, va * alpha.sin()),
        attitude: euler.to_quaternion(),
        omega_body_rps: if turn_rate == 0.0 {
            Vector3::zeros()
        } else {
            turn_rate
                * Vector3::new(
                    -theta.sin(),
                    phi.sin() * theta.cos(),
                    phi.cos() * theta.cos(),
                )
        },
    };
    let command = ActuatorCommand {
        elevator_rad: z[3],
        aileron_rad: z[4],
        rudder_rad: z[5],
        throttle: z[6],
    };
    (state, command)
}

fn equations(
    params: &AircraftParams,
    mp: &MassProperties,
    request: &TrimRequest,
    z: &Unknowns,
) -> Unknowns {
    let (state, command) = candidate(request, z);
    let fm = forces_moments(params, &state, &WindSample::default(), &command);
    let d = derivatives(mp, &state, &fm.total);
    let climb_rate = -d.position_ned_mps.z;
    Unknowns::from_column_slice(&[
        d.velocity_body_mps2.x,
        d.velocity_body_mps2.y,
        d.velocity_body_mps2.z,
        d.omega_body_rps2.x,
        d.omega_body_rps2.y,
        d.omega_body_rps2.z,
        climb_rate - request.airspeed_mps * request.flight_path_rad.sin(),
    ])
}

/// Euler-angle rates of a body with attitude `e` turning at `omega` (Beard & McLain eq. 3.3).
pub fn euler_rates(e: &EulerAngles, omega: &Vector3<f64>) -> Vector3<f64> {
    let (sp, cp) = e.roll_rad.sin_cos();
    let (st, ct) = e.pitch_rad.sin_cos();
    let (p, q, r) = (omega.x, omega.y, omega.z);
    Vector3::new(
        p + (q * sp + r * cp) * st / ct,
        q * cp - r * sp,
        (q * sp + r * cp) / ct,
    )
}

fn full_residual(
    params: &AircraftParams,
    mp: &MassProperties,
    request: &TrimRequest,
    z: &Unknowns,
) -> f64 {
    let (state, _) = candidate(request, z);
    let eq = equations(params, mp, request, z);
    let rates = euler_rates(&state.euler(), &state.omega_body_rps);
    let extra = Vector3::new(rates.x, rates.y, rates.z - request.turn_rate_rps());
    (eq.norm_squared() + extra.norm_squared()).sqrt()
}

impl TrimError {
    /// True when the request itself is at fault (bad numbers, or a flight the aircraft cannot
    /// fly); false when the solver or the parameters failed.
    pub fn is_request_error(&self) -> bool {
        !matches!(self, TrimError::Params(_) | TrimError::NotConverged { .. })
    }
}

/// The largest lift coefficient of the wing before the stall blend sets in: C_L at the largest
/// angle of attack whose blend sigma(alpha) stays under the stall limit (found by bisection).
pub fn max_unstalled_lift_coefficient(params: &AircraftParams) -> f64 {
    let (mut lo, mut hi) = (0.0, params.longitudinal.stall_alpha_rad.max(0.0) + 0.5);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if stall_blend(params, mid) > STALL_BLEND_LIMIT {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    crate::aero::lift_coefficient(params, lo)
}

/// Trims `params` for `request`.
pub fn trim(params: &AircraftParams, request: &TrimRequest) -> Result<Trim, TrimError> {
    params.validate()?;
    let va = request.airspeed_mps;
    if !va.is_finite() || va <= 0.0 {
        return Err(TrimError::BadAirspeed(va));
    }
    let gamma = request.flight_path_rad;
    if !gamma.is_finite() || gamma.abs() >= std::f64::consts::FRAC_PI_2 {
        return Err(TrimError::BadFlightPath(gamma));
    }
    if let Some(r) = request.turn_radius_m
        && (!r.is_finite() || r == 0.0)
    {
        return Err(TrimError::BadRadius(r));
    }
    let mp = MassProperties::of(params);
    let lo = &params.longitudinal;

    // A coordinated turn banks to tan(phi) = Va^2 cos(gamma) / (g R); the wing must then carry the
    // load factor 1/cos(phi). If that takes more lift than the wing gives below the stall, no trim
    // exists: say so rather than let Newton wander.
    let g = params.gravity_mps2;
    let turn_bank =
        (va * va * gamma.cos() / (g * request.turn_radius_m.unwrap_or(f64::INFINITY))).atan();
    let load_factor = 1.0 / turn_bank.cos();
    let q_bar_s = 0.5 * params.air_density_kgm3 * va * va * params.wing_area_m2;
    let cl_needed = load_factor * params.mass_kg * g * gamma.cos() / q_bar_s;
    let cl_max = max_unstalled_lift_coefficient(params);
    if cl_needed > cl_max {
        return Err(TrimError::NeedsTooMuchLift {
            lift_coefficient: cl_needed,
            max_lift_coefficient: cl_max,
            load_factor,
        });
    }

    // Initial guess from the textbook balances: lift carries the load factor of the bank,
    // the pitching moment is balanced by the elevator.
    let g = params.gravity_mps2;
    let phi0 =
        (va * va * gamma.cos() / (g * request.turn_radius_m.unwrap_or(f64::INFINITY))).atan();
    let q_bar_s = 0.5 * params.air_density_kgm3 * va * va * params.wing_area_m2;
    let cl_needed = params.mass_kg * g * gamma.cos() / (q_bar_s * phi0.cos());
    let alpha0 = ((cl_needed - lo.c_l_0) / lo.c_l_alpha).clamp(-0.3, 0.3);
    let de0 = (-(lo.c_m_0 + lo.c_m_alpha * alpha0) / lo.c_m_delta_e).clamp(-0.7, 0.7);
    let mut z = Unknowns::from_column_slice(&[alpha0, phi0, alpha0 + gamma, de0, 0.0, 0.0, 0.5]);

    let mut f = equations(params, &mp, request, &z);
    let mut iterations = 0;
    while f.norm() > TOLERANCE && iterations < MAX_ITERATIONS {
        iterations += 1;
        let mut jac = SMatrix::<f64, UNKNOWNS, UNKNOWNS>::zeros();
        for j in 0..UNKNOWNS {
            let h = 1e-6;
            let mut zp = z;
            let mut zm = z;
            zp[j] += h;
            zm[j] -= h;
            let col = (equations(params, &mp, request, &zp) - equations(params, &mp, request, &zm))
                / (2.0 * h);
            jac.set_column(j, &col);
        }
        let Some(step) = jac.lu().solve(&(-f)) else {
            break;
        };
        // Backtracking: halve the step until the residual falls.
        let mut lambda = 1.0;
        let mut improved = false;
        while lambda > 1e-6 {
            let trial = z + step * lambda;
            let f_trial = equations(params, &mp, request, &trial);
            if f_trial.norm() < f.norm() {
                z = trial;
                f = f_trial;
                improved = true;
                break;
            }
            lambda *= 0.5;
        }
        if !improved {
            break;
        }
    }
    let residual = full_residual(params, &mp, request, &z);
    let converged = f.norm() <= TOLERANCE;
    if !converged || !residual.is_finite() {
        return Err(TrimError::NotConverged {
            residual: f.norm(),
            iterations,
        });
    }

    let (state, command) = candidate(request, &z);
    let alpha = z[0];
    if stall_blend(params, alpha) > STALL_BLEND_LIMIT {
        return Err(TrimError::Stalled {
            alpha_deg: alpha.to_degrees(),
        });
    }
    let limits = &params.limits;
    let surface_checks = [
        (
            TrimLimit::Elevator,
            command.elevator_rad,
            limits.elevator_max_rad,
        ),
        (
            TrimLimit::Aileron,
            command.aileron_rad,
            limits.aileron_max_rad,
        ),
        (TrimLimit::Rudder, command.rudder_rad, limits.rudder_max_rad),
    ];
    for (limit, value, max) in surface_checks {
        if value.abs() > max {
            return Err(TrimError::BeyondLimit { limit, value, max });
        }
    }
    if command.throttle > 1.0 || command.throttle < 0.0 {
        return Err(TrimError::BeyondLimit {
            limit: TrimLimit::Throttle,
            value: command.throttle,
            max: if command.throttle > 1.0 { 1.0 } else { 0.0 },
        });
    }
    Ok(Trim {
        request: *request,
        alpha_rad: alpha,
        beta_rad: 0.0,
        euler: state.euler(),
        state,
        command,
        residual,
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_trim_at_25_mps_has_zero_derivatives() {
        let p = AircraftParams::aerosonde();
        let t = trim(&p, &TrimRequest::level(25.0)).unwrap();
        assert!(t.residual < 1e-10, "residual {}", t.residual);
        // Level: pitch equals alpha, wings (nearly) level, throttle inside its range.
        assert!((t.euler.pitch_rad - t.alpha_rad).abs() < 1e-9);
        assert!(t.euler.roll_rad.abs() < 0.02);
        assert!(t.command.throttle > 0.0 && t.command.throttle < 1.0);
        let fm = forces_moments(&p, &t.state, &WindSample::default(), &t.command);
        let d = derivatives(&MassProperties::of(&p), &t.state, &fm.total);
        assert!((d.position_ned_mps.x - 25.0).abs() < 1e-8);
        assert!(d.position_ned_mps.z.abs() < 1e-9);
    }

    /// Trim must converge over Va in [18, 35] m/s, gamma in [-5, 5] deg, R none or at
    /// least 150 m. Newton converges everywhere in that box; at the fast, climbing corner (Va = 35 m/s,
    /// gamma = 5 deg) the Aerosonde's motor cannot give the thrust (throttle 1.013 needed), and the
    /// request is refused with that reason. The test proves it is the motor, not the solver: with
    /// 5 % more battery voltage the same request trims.
    #[test]
    fn trim_converges_over_the_envelope() {
        let p = AircraftParams::aerosonde();
        let mut stronger = p.clone();
        stronger.propulsion.max_voltage_v *= 1.05;
        let mut refused = Vec::new();
        for va in [18.0, 21.0, 25.0, 30.0, 33.0, 35.0] {
            for gamma_deg in [-5.0, -2.5, 0.0, 2.5, 5.0] {
                for radius in [None, Some(150.0), Some(-150.0), Some(400.0)] {
                    let req = TrimRequest {
                        airspeed_mps: va,
                        flight_path_rad: f64::to_radians(gamma_deg),
                        turn_radius_m: radius,
                    };
                    let t = match trim(&p, &req) {
                        Ok(t) => t,
                        Err(TrimError::BeyondLimit {
                            limit: TrimLimit::Throttle,
                            value,
                            ..
                        }) if value > 1.0 => {
                            refused.push((va, gamma_deg));
                            trim(&stronger, &req).unwrap_or_else(|e| {
                                panic!(
                                    "Va {va} gamma {gamma_deg} R {radius:?}, stronger motor: {e}"
                                )
                            })
                        }
                        Err(e) => panic!("Va {va} gamma {gamma_deg} R {radius:?}: {e}"),
                    };
                    assert!(t.residual < 1e-10, "{req:?}: residual {}", t.residual);
                    // A turn to the right banks right, and the other way, by about the
                    // coordinated-turn bank atan(Va^2 cos(gamma) / (g R)).
                    if let Some(r) = radius {
                        assert_eq!(t.euler.roll_rad.signum(), r.signum());
                        let expected = (va * va * req.flight_path_rad.cos()
                            / (p.gravity_mps2 * r.abs()))
                        .atan();
                        assert!((t.euler.roll_rad.abs() - expected).abs() < 0.01);
                    }
                }
            }
        }
        assert!(
            refused
                .iter()
                .all(|&(va, gamma)| va == 35.0 && gamma == 5.0),
            "refused: {refused:?}"
        );
    }

    #[test]
    fn impossible_requests_are_refused_with_the_reason() {
        let p = AircraftParams::aerosonde();
        assert_eq!(
            trim(&p, &TrimRequest::level(0.0)).unwrap_err(),
            TrimError::BadAirspeed(0.0)
        );
        assert!(matches!(
            trim(&p, &TrimRequest::level(f64::NAN)),
            Err(TrimError::BadAirspeed(_))
        ));
        // Far too slow: the wing cannot carry the weight below stall.
        assert!(matches!(
            trim(&p, &TrimRequest::level(8.0)),
            Err(TrimError::NeedsTooMuchLift { .. })
        ));
        // Far too fast for the motor.
        assert!(matches!(
            trim(&p, &TrimRequest::level(80.0)),
            Err(TrimError::BeyondLimit {
                limit: TrimLimit::Throttle,
                value,
                ..
            }) if value > 1.0
        ));
        // A 10 m turn at 25 m/s needs a bank near 81 deg and a load factor above 6.
        let tight = TrimRequest {
            airspeed_mps: 25.0,
            flight_path_rad: 0.0,
            turn_radius_m: Some(10.0),
        };
        let err = trim(&p, &tight).unwrap_err();
        assert!(err.is_request_error(), "{err}");
        assert!(
            matches!(err, TrimError::NeedsTooMuchLift { load_factor, .. } if load_factor > 6.0),
            "{err}"
        );
        let mut nan_mass = p.clone();
        nan_mass.mass_kg = f64::NAN;
        let err = trim(&nan_mass, &TrimRequest::level(25.0)).unwrap_err();
        assert!(matches!(err, TrimError::Params(_)) && !err.is_request_error());
        let zero = TrimRequest {
            turn_radius_m: Some(0.0),
            ..tight
        };
        assert_eq!(trim(&p, &zero).unwrap_err(), TrimError::BadRadius(0.0));
    }
}
