//! Motor and propeller: thrust and torque from throttle and airspeed (Beard & McLain, supplement
//! to chapter 4, "propeller thrust and torque"; `mavsim` `_motor_thrust_torque`).

use shared::aircraft::PropulsionParams;
use std::f64::consts::PI;

/// What the propeller does at one operating point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PropellerOutput {
    /// Thrust along body x (N); negative when the propeller brakes (windmilling).
    pub thrust_n: f64,
    /// Propeller torque Q_p (N m); it enters the rolling moment with a minus sign.
    pub torque_nm: f64,
    /// Propeller speed Omega (rad/s).
    pub speed_radps: f64,
}

/// Thrust and torque at airspeed `airspeed_mps` and throttle `throttle` in [0, 1].
///
/// The motor speed solves the balance of motor torque and propeller torque, a quadratic
/// a Omega^2 + b Omega + c = 0 whose positive root is taken. Where the model has no positive root
/// (a motor unable to turn the propeller against the airstream) the propeller speed is floored at
/// zero, as a real one cannot spin backwards under its motor.
pub fn thrust_and_torque(
    prop: &PropulsionParams,
    air_density_kgm3: f64,
    airspeed_mps: f64,
    throttle: f64,
) -> PropellerOutput {
    let rho = air_density_kgm3;
    let d = prop.prop_diameter_m;
    let va = airspeed_mps;
    let [c_q0, c_q1, c_q2] = prop.c_q;
    let [c_t0, c_t1, c_t2] = prop.c_t;
    let v_in = prop.max_voltage_v * throttle;
    let a = c_q0 * rho * d.powi(5) / (2.0 * PI).powi(2);
    let b = c_q1 * rho * d.powi(4) / (2.0 * PI) * va
        + prop.kq_nm_per_a * prop.kv_vs_per_rad / prop.motor_resistance_ohm;
    let c = c_q2 * rho * d.powi(3) * va * va - prop.kq_nm_per_a / prop.motor_resistance_ohm * v_in
        + prop.kq_nm_per_a * prop.no_load_current_a;
    let discriminant = b * b - 4.0 * a * c;
    let omega = if discriminant < 0.0 {
        0.0
    } else {
        // NaN inputs stay NaN (f64::max would turn them into 0 and hide them).
        let root = (-b + discriminant.sqrt()) / (2.0 * a);
        if root < 0.0 { 0.0 } else { root }
    };
    // With n = Omega / (2 pi) and the advance ratio J = Va / (n D), rho n^2 D^4 C_T(J) expands to
    // rho (C_T0 n^2 D^4 + C_T1 n Va D^3 + C_T2 Va^2 D^2): the same thrust without dividing by n,
    // so it stays finite when the propeller stops. Likewise for the torque with one more D.
    let n = omega / (2.0 * PI);
    let thrust_n =
        rho * (c_t0 * n * n * d.powi(4) + c_t1 * n * va * d.powi(3) + c_t2 * va * va * d * d);
    let torque_nm =
        rho * (c_q0 * n * n * d.powi(5) + c_q1 * n * va * d.powi(4) + c_q2 * va * va * d.powi(3));
    PropellerOutput {
        thrust_n,
        torque_nm,
        speed_radps: omega,
    }
}
