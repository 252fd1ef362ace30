//! The guidance model between plan and autopilot: a plan is a trajectory of the point-mass model
//! on a time grid; the autopilot takes airspeed, course, altitude, climb rate and a bank
//! feed-forward. This module turns one into the other, and carries plans forward in time.
//!
//! The model is Beard & McLain's kinematic guidance model of an aircraft under its autopilot
//! (chapter 9), written in Cartesian form so that it is linear: NED position and velocity driven
//! by an acceleration, p' = v, v' = a. Its nonlinear limits are linearised each cycle about the
//! previous plan's direction of travel d (unit, horizontal) and the normal n to it:
//! airspeed band Vmin <= d.(v - w) <= Vmax (w the steady wind), turn rate from the bank limit
//! |n.a| <= g tan(phi_max) (a coordinated turn at bank phi has lateral acceleration g tan(phi)),
//! along-track acceleration |d.a| <= thrust margin, climb rate |v_d| <= limit. The linearisation is
//! time-varying (it follows the previous plan), the model is not.
//!
//! Vertically the model is the autopilot's closed altitude loop itself (Beard & McLain's guidance
//! model, chapter 9.3: h'' = w^2 (h_c - h) - 2 zeta w h'), and the plan's input is the altitude
//! command: the MPC decides what the autopilot is told, and predicts how it answers.
//!
//! What the autopilot is sent: the plan's first altitude command (no climb feed-forward: the
//! model already accounts for the loop's response), the course and airspeed of the planned
//! velocity (airspeed relative to the steady wind) a lookahead after the command takes effect
//! (about the time constant of the autopilot's course and airspeed loops, so that the loops are
//! asked for where the plan will be when they get there), and the bank of a coordinated turn at
//! the planned lateral acceleration when the command takes effect, atan(a_lat / g), as roll
//! feed-forward.

use crate::problem::AgentPlan;
use nalgebra::{Vector2, Vector3};
use shared::GuidanceCommand;

/// A plan with the time of its step 0.
#[derive(Debug, PartialEq, Default)]
pub struct TimedPlan {
    /// Simulated time of step 0 (s).
    pub start_time_s: f64,
    /// Prediction step (s).
    pub step_s: f64,
    /// The trajectory.
    pub plan: AgentPlan,
}

impl Clone for TimedPlan {
    fn clone(&self) -> Self {
        Self {
            start_time_s: self.start_time_s,
            step_s: self.step_s,
            plan: self.plan.clone(),
        }
    }

    /// Into the vectors already there: the MPC's steady state copies plans without the heap.
    fn clone_from(&mut self, source: &Self) {
        self.start_time_s = source.start_time_s;
        self.step_s = source.step_s;
        self.plan.clone_from(&source.plan);
    }
}

impl TimedPlan {
    /// Which step interval `t` falls in and how far into it (clamped to the plan; past its end
    /// the last interval is extended).
    fn locate(&self, t_s: f64) -> (usize, f64) {
        let steps = self.plan.accelerations_ned_mps2.len();
        let since = (t_s - self.start_time_s).max(0.0);
        let k = ((since / self.step_s).floor() as usize).min(steps.saturating_sub(1));
        (k, since - k as f64 * self.step_s)
    }

    /// Planned position at `t` (exact between grid points: constant acceleration per step; past
    /// the end, straight on at the final velocity).
    pub fn position_at(&self, t_s: f64) -> Vector3<f64> {
        let end = self.start_time_s + self.step_s * self.plan.accelerations_ned_mps2.len() as f64;
        if t_s > end {
            let p = self
                .plan
                .positions_ned_m
                .last()
                .copied()
                .unwrap_or_default();
            let v = self
                .plan
                .velocities_ned_mps
                .last()
                .copied()
                .unwrap_or_default();
            return p + v * (t_s - end);
        }
        let (k, tau) = self.locate(t_s);
        let p = self.plan.positions_ned_m[k];
        let v = self.plan.velocities_ned_mps[k];
        let a = self.plan.accelerations_ned_mps2[k];
        p + v * tau + a * (0.5 * tau * tau)
    }

    /// Planned velocity at `t`.
    pub fn velocity_at(&self, t_s: f64) -> Vector3<f64> {
        let end = self.start_time_s + self.step_s * self.plan.accelerations_ned_mps2.len() as f64;
        if t_s > end {
            return self
                .plan
                .velocities_ned_mps
                .last()
                .copied()
                .unwrap_or_default();
        }
        let (k, tau) = self.locate(t_s);
        self.plan.velocities_ned_mps[k] + self.plan.accelerations_ned_mps2[k] * tau
    }

    /// The altitude command in force at `t` (m): the plan's vertical input (the last one past
    /// the end).
    pub fn altitude_command_at(&self, t_s: f64) -> f64 {
        let (k, _) = self.locate(t_s);
        self.plan
            .altitude_commands_m
            .get(k)
            .copied()
            .unwrap_or_else(|| -self.plan.positions_ned_m.last().map_or(0.0, |p| p.z))
    }

    /// The altitude loop's integral state at `t`, interpolated (the last one past the end).
    pub fn altitude_loop_integral_at(&self, t_s: f64) -> f64 {
        let xs = &self.plan.altitude_loop_integrals;
        let (k, tau) = self.locate(t_s);
        match (xs.get(k), xs.get(k + 1)) {
            (Some(a), Some(b)) => a + (b - a) * (tau / self.step_s).min(1.0),
            (Some(a), None) => *a,
            _ => 0.0,
        }
    }

    /// Planned acceleration at `t` (zero past the end).
    pub fn acceleration_at(&self, t_s: f64) -> Vector3<f64> {
        let end = self.start_time_s + self.step_s * self.plan.accelerations_ned_mps2.len() as f64;
        if t_s >= end {
            return Vector3::zeros();
        }
        self.plan.accelerations_ned_mps2[self.locate(t_s).0]
    }

    /// Positions at `t0 + k dt` for k = 1..=n, into `out` (its contents replaced): this plan
    /// carried to a new cycle.
    pub fn positions_into(&self, t0_s: f64, dt_s: f64, n: usize, out: &mut Vec<Vector3<f64>>) {
        out.clear();
        out.extend((1..=n).map(|k| self.position_at(t0_s + dt_s * k as f64)));
    }

    /// Horizontal directions of travel (unit) at `t0 + k dt` for k = 0..=n, into `out` (its
    /// contents replaced).
    pub fn directions_into(&self, t0_s: f64, dt_s: f64, n: usize, out: &mut Vec<Vector2<f64>>) {
        out.clear();
        out.extend(
            (0..=n).map(|k| horizontal_direction(&self.velocity_at(t0_s + dt_s * k as f64))),
        );
    }
}

/// Unit horizontal direction of a velocity (north if it has none).
pub fn horizontal_direction(v: &Vector3<f64>) -> Vector2<f64> {
    let h = Vector2::new(v.x, v.y);
    let n = h.norm();
    if n > 1e-9 { h / n } else { Vector2::x() }
}

/// Course rate (rad/s, positive turning right) of a velocity changing at an acceleration.
pub fn course_rate(v: &Vector3<f64>, a: &Vector3<f64>) -> f64 {
    let speed_sq = v.x * v.x + v.y * v.y;
    if speed_sq < 1e-9 {
        0.0
    } else {
        (v.x * a.y - v.y * a.x) / speed_sq
    }
}

/// What the aircraft measures now, which the airspeed command is relative to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredSpeeds {
    /// Airspeed (m/s), gusts included.
    pub airspeed_mps: f64,
    /// Horizontal ground speed (m/s).
    pub ground_speed_mps: f64,
}

/// The autopilot command that flies `plan` from `t_s` on, looking `lookahead_s` ahead, for an
/// aircraft that now measures `now`, under gravity `gravity_mps2`.
///
/// The plan speaks ground velocity; the autopilot holds airspeed. The airspeed command is the
/// measured airspeed plus the change of ground speed the plan asks for, so that a gust (which moves
/// airspeed and ground speed apart) is not read as a speed to hold: converting the planned ground
/// velocity with the steady wind alone would make the throttle chase every gust.
pub fn command_from_plan(
    plan: &TimedPlan,
    t_s: f64,
    lookahead_s: f64,
    now: &MeasuredSpeeds,
    gravity_mps2: f64,
) -> GuidanceCommand {
    let ahead = t_s + lookahead_s;
    let v = plan.velocity_at(ahead);
    let v_now = plan.velocity_at(t_s);
    let a_now = plan.acceleration_at(t_s);
    let ground_speed = Vector2::new(v_now.x, v_now.y).norm();
    let lateral_accel = course_rate(&v_now, &a_now) * ground_speed;
    // Horizontal speeds only: the plan's climb rates (a few m/s at most) change the airspeed by
    // well under 1 %, and leaving them out keeps the vertical channel's transients off the throttle.
    let planned_ground_speed = Vector2::new(v.x, v.y).norm();
    GuidanceCommand {
        airspeed_mps: now.airspeed_mps + planned_ground_speed - now.ground_speed_mps,
        course_rad: v.y.atan2(v.x),
        altitude_m: plan.altitude_command_at(t_s),
        climb_rate_mps: None,
        roll_feedforward_rad: Some((lateral_accel / gravity_mps2).atan()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn turning_plan() -> TimedPlan {
        // 4 steps of 0.5 s: constant acceleration east while flying north at 25 m/s.
        let a = Vector3::new(0.0, 2.0, 0.0);
        let mut p = vec![Vector3::new(0.0, 0.0, -100.0)];
        let mut v = vec![Vector3::new(25.0, 0.0, -1.0)];
        for k in 0..4 {
            let (pk, vk) = (p[k], v[k]);
            p.push(pk + vk * 0.5 + a * 0.125);
            v.push(vk + a * 0.5);
        }
        TimedPlan {
            start_time_s: 10.0,
            step_s: 0.5,
            plan: AgentPlan {
                positions_ned_m: p,
                velocities_ned_mps: v,
                accelerations_ned_mps2: vec![a; 4],
                altitude_commands_m: vec![101.0, 102.0, 103.0, 104.0],
                altitude_loop_integrals: vec![0.0; 5],
            },
        }
    }

    #[test]
    fn interpolation_matches_the_grid_and_extrapolates_straight() {
        let tp = turning_plan();
        for k in 0..=4 {
            let t = 10.0 + 0.5 * k as f64;
            assert!((tp.position_at(t) - tp.plan.positions_ned_m[k]).norm() < 1e-12);
            assert!((tp.velocity_at(t) - tp.plan.velocities_ned_mps[k]).norm() < 1e-12);
        }
        let end_v = tp.plan.velocities_ned_mps[4];
        let after = tp.position_at(13.0) - tp.plan.positions_ned_m[4];
        assert!((after - end_v * 1.0).norm() < 1e-12);
    }

    #[test]
    fn command_carries_course_speed_altitude_climb_and_bank() {
        let tp = turning_plan();
        // Flying 25 m/s over the ground at 27 m/s airspeed (a headwind): the plan holds its ground
        // speed, so the command holds the airspeed.
        let now = MeasuredSpeeds {
            airspeed_mps: 27.0,
            ground_speed_mps: 25.0,
        };
        let cmd = command_from_plan(&tp, 10.0, 0.0, &now, 9.81);
        assert!(cmd.course_rad.abs() < 1e-12);
        assert!((cmd.airspeed_mps - 27.0).abs() < 1e-12);
        assert_eq!(cmd.altitude_m, 101.0);
        assert_eq!(cmd.climb_rate_mps, None);
        // 2 m/s^2 to the right at 25 m/s: a right bank of atan(2 / g).
        let bank = cmd.roll_feedforward_rad.unwrap();
        assert!((bank - (2.0f64 / 9.81).atan()).abs() < 1e-12);
        // With a lookahead the course is the plan's a second later: turned right.
        let ahead = command_from_plan(&tp, 10.0, 1.0, &now, 9.81);
        // A second later the plan is 25.08 m/s over the ground: 0.08 m/s more airspeed.
        let faster = (25.0f64 * 25.0 + 4.0).sqrt() - 25.0;
        assert!((ahead.airspeed_mps - (27.0 + faster)).abs() < 1e-12);
        assert!((ahead.course_rad - (2.0f64 / 25.0).atan()).abs() < 1e-12);
        // The altitude command is the plan's input in force now, not a lookahead.
        assert_eq!(ahead.altitude_m, 101.0);
        let later = command_from_plan(&tp, 11.2, 0.0, &now, 9.81);
        assert_eq!(later.altitude_m, 103.0);
    }
}
