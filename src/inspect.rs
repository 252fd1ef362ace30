//! What a scenario describes, told without flying it: `formation check FILE` and `formation
//! scenarios`. The sizes of the MPC's QPs come from building the MPC itself, so what is printed
//! is what a run would solve.

use crate::formation_run::{self, RunError};
use mpc::FormationMpc;
use shared::AircraftParams;
use shared::scenario::Scenario;
use std::fmt::Write;

/// The snake_case name serde gives a unit variant (`leader_follower`, `triangle`, ...).
fn serde_name<T: serde::Serialize>(value: &T) -> String {
    match serde_json::to_value(value) {
        Ok(serde_json::Value::String(s)) => s,
        _ => "?".to_string(),
    }
}

/// The size of one QP of the MPC.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QpSize {
    /// Decision variables.
    pub variables: usize,
    /// Constraint rows.
    pub constraints: usize,
}

/// The QPs a run of `scenario` solves each MPC cycle: one for the formation (centralized) or one
/// per aircraft (decentralized). The MPC is built and plans once from the start to find out.
pub fn qp_sizes(scenario: &Scenario) -> Result<Vec<QpSize>, RunError> {
    let mut mpc = FormationMpc::new(scenario, formation_run::altitude_loop_model(scenario)?)?;
    // The QPs are built on first use: plan once from the start.
    let states: Vec<_> = formation_run::build_loops(scenario)?
        .iter()
        .map(|l| l.plant().vehicle_state())
        .collect();
    mpc.step(0.0, &states)?;
    Ok(mpc
        .qps()
        .map(|qp| QpSize {
            variables: qp.variables(),
            constraints: qp.constraints(),
        })
        .collect())
}

/// The vehicles of each distinct airframe model, in the order of their first vehicle.
fn airframe_groups(s: &Scenario) -> Vec<(Vec<usize>, &AircraftParams)> {
    let mut groups: Vec<(Vec<usize>, &AircraftParams)> = Vec::new();
    for (i, frame) in s.airframes.iter().enumerate() {
        match groups.iter_mut().find(|(_, m)| **m == frame.model) {
            Some((vehicles, _)) => vehicles.push(i),
            None => groups.push((vec![i], &frame.model)),
        }
    }
    groups
}

fn airframe_name(p: &AircraftParams) -> String {
    let base = AircraftParams::aerosonde();
    let changed = differences(&base, p);
    match changed.len() {
        0 => "an Aerosonde (Beard & McLain)".to_string(),
        1..=6 => format!("an Aerosonde with {}", changed.join(", ")),
        _ => format!(
            "a custom aircraft ({} kg, {} m span, {} V)",
            p.mass_kg, p.span_m, p.propulsion.max_voltage_v
        ),
    }
}

/// `key = value` for each parameter where `p` is not `base`, in the file's key paths.
fn differences(base: &AircraftParams, p: &AircraftParams) -> Vec<String> {
    fn walk(prefix: &str, a: &toml::Table, b: &toml::Table, out: &mut Vec<String>) {
        for (key, vb) in b {
            let path = if prefix.is_empty() {
                key.clone()
            } else {
                format!("{prefix}.{key}")
            };
            match (a.get(key), vb) {
                (Some(toml::Value::Table(ta)), toml::Value::Table(tb)) => walk(&path, ta, tb, out),
                (Some(va), vb) if va == vb => {}
                (_, vb) => out.push(format!("{path} = {vb}")),
            }
        }
    }
    let mut out = Vec::new();
    if let (Ok(a), Ok(b)) = (toml::Table::try_from(base), toml::Table::try_from(p)) {
        walk("", &a, &b, &mut out);
    }
    out
}

/// An airframe's envelope, beside the MPC's bounds, and the autopilot gains designed for it;
/// first, if `named`, which vehicles it is and what.
fn airframe_lines(
    out: &mut String,
    s: &Scenario,
    vehicles: &[usize],
    model: &AircraftParams,
    named: bool,
) {
    let list: Vec<String> = vehicles.iter().map(usize::to_string).collect();
    let who = match vehicles {
        [v] => format!("vehicle {v}"),
        _ => format!("vehicles {}", list.join(", ")),
    };
    let cruise = vehicles
        .first()
        .and_then(|&v| s.vehicles.get(v))
        .map_or(25.0, |v| v.airspeed_mps);
    if named {
        let _ = writeln!(out, "              {who}: {}", airframe_name(model));
    }
    match aircraft_model::envelope::envelope(model, cruise) {
        Ok(e) => {
            let b = &s.mpc.bounds;
            let _ = writeln!(
                out,
                "                flies level {:.1} to {:.1} m/s and climbs {:.1} m/s at {} m/s \
                 (the MPC plans {} to {} m/s, {} m/s)",
                e.stall_speed_mps,
                e.max_level_speed_mps,
                e.max_climb_rate_mps,
                e.climb_airspeed_mps,
                b.airspeed_min_mps,
                b.airspeed_max_mps,
                b.climb_rate_max_mps
            );
        }
        Err(e) => {
            let _ = writeln!(out, "                envelope: {e}");
        }
    }
    let design = autopilot::DesignParams::default();
    match autopilot::design(model, &design) {
        Ok((g, _)) => {
            let _ = writeln!(
                out,
                "                autopilot at {} m/s: roll kp {:.3} kd {:.3}, course kp {:.3} ki \
                 {:.3}, pitch kp {:.3} kd {:.3}, altitude kp {:.4} ki {:.4}, airspeed kp {:.3} \
                 ki {:.3}, band {:.1} m",
                design.design_airspeed_mps,
                g.roll_kp,
                g.roll_kd,
                g.course_kp,
                g.course_ki,
                g.pitch_kp,
                g.pitch_kd,
                g.altitude_kp,
                g.altitude_ki,
                g.airspeed_kp,
                g.airspeed_ki,
                g.altitude_band_m
            );
        }
        Err(e) => {
            let _ = writeln!(out, "                autopilot design: {e}");
        }
    }
}

/// The text `formation check` prints: aircraft, formation, route, obstacles, wind, rates and MPC
/// sizes.
pub fn describe(scenario: &Scenario, qps: &[QpSize]) -> String {
    let mut out = String::new();
    let s = scenario;
    let n = s.vehicles.len();
    let _ = writeln!(out, "scenario {}: {} s of flight", s.name, s.duration_s);
    let roles = match n {
        1 => "one aircraft".to_string(),
        _ => format!("{n} aircraft: a leader and {} wingmen", n - 1),
    };
    let groups = airframe_groups(s);
    match groups.as_slice() {
        [(_, model)] => {
            let _ = writeln!(out, "  aircraft    {roles}, each {}", airframe_name(model));
        }
        _ => {
            let _ = writeln!(out, "  aircraft    {roles}, of {} airframes", groups.len());
        }
    }
    // One airframe is named on the line above; several each on their own.
    let named = groups.len() > 1;
    for (vehicles, model) in &groups {
        airframe_lines(&mut out, s, vehicles, model, named);
    }
    for (i, frame) in s.airframes.iter().enumerate() {
        if !frame.mismatch.is_none() {
            let _ = writeln!(
                out,
                "              vehicle {i}'s plant is off from its model: mass x{}, thrust x{} \
                 (its controllers do not know)",
                frame.mismatch.mass, frame.mismatch.thrust
            );
        }
    }
    let f = &s.formation;
    let _ = writeln!(
        out,
        "  formation   {}, spacing {} m, {}",
        serde_name(&f.shape),
        f.spacing_m,
        serde_name(&f.architecture)
    );
    for (i, slot) in f.slots.iter().enumerate() {
        let _ = writeln!(
            out,
            "              slot {i}: {:+.1} m forward, {:+.1} m right, {:+.1} m down",
            slot.x + 0.0,
            slot.y + 0.0,
            slot.z + 0.0
        );
    }
    for e in &s.events {
        let _ = writeln!(out, "  event       at {} s: {}", e.time_s, e.description);
    }
    for (i, v) in s.vehicles.iter().enumerate() {
        let p = v.position_ned_m;
        let _ = writeln!(
            out,
            "  start {i:<5} {:.0} m N, {:.0} m E, {:.0} m up, course {:.0} deg{}, {} m/s",
            p.x,
            p.y,
            -p.z,
            v.course_rad.to_degrees(),
            if v.heading_rad == v.course_rad {
                String::new()
            } else {
                format!(
                    " (heading {:.1} deg into the wind)",
                    v.heading_rad.to_degrees()
                )
            },
            (v.airspeed_mps * 1e9).round() / 1e9
        );
    }
    let r = &s.route;
    let radius = r.min_turn_radius_m();
    let _ = writeln!(
        out,
        "  route       {}, {:.0} m a {}, {:.0} s {}\n              \
         tightest turn {}, steepest climb {:.2} m/s",
        if r.is_closed() { "closed" } else { "open" },
        r.lap_length_m(),
        if r.is_closed() { "lap" } else { "pass" },
        r.lap_duration_s(),
        match r.timing_wind_ne_mps() {
            None => "at the route's speeds (over the ground)".to_string(),
            Some(_) => {
                let (lo, hi) = r.ground_speed_range_mps();
                format!(
                    "at the route's airspeeds in the steady wind, {lo:.1} to {hi:.1} m/s over \
                     the ground"
                )
            }
        },
        if radius.is_finite() {
            format!("{radius:.0} m")
        } else {
            "none".to_string()
        },
        r.max_climb_rate_mps()
    );
    match &s.sensors {
        None => {
            let _ = writeln!(
                out,
                "  sensors     none: the controllers read the true state"
            );
        }
        Some(n) => {
            let _ = writeln!(
                out,
                "  sensors     IMU (gyro {} deg/s, accel {} m/s^2), GNSS {} Hz {} s late ({} m, {} m/s; \
                 shared {} m), air data ({} m/s, baro {} m), heading {} Hz ({} deg); seed {}\n              \
                 EKF of position, velocity, attitude and IMU biases; untrustworthy past {} m",
                n.imu.gyro_noise_dps,
                n.imu.accel_noise_mps2,
                n.gnss.rate_hz,
                n.gnss.latency_s,
                n.gnss.position_noise_m,
                n.gnss.velocity_noise_mps,
                n.gnss.common_bias_m,
                n.air_data.airspeed_noise_mps,
                n.air_data.baro_noise_m,
                n.magnetometer.rate_hz,
                n.magnetometer.heading_noise_deg,
                n.seed,
                n.trust.position_std_max_m,
            );
            for o in &n.gnss.outages {
                let _ = writeln!(
                    out,
                    "              no GNSS from {} s for {} s",
                    o.at_s, o.duration_s
                );
            }
        }
    }
    if s.obstacles.is_empty() {
        let _ = writeln!(out, "  obstacles   none");
    }
    for (i, o) in s.obstacles.iter().enumerate() {
        let top = o
            .top_altitude_m
            .map_or_else(|| "unbounded above".to_string(), |t| format!("top {t} m"));
        let drift = if o.velocity_ne_mps.norm() > 0.0 {
            format!(
                ", drifting {:+.1} m/s N {:+.1} m/s E",
                o.velocity_ne_mps.x, o.velocity_ne_mps.y
            )
        } else {
            String::new()
        };
        let _ = writeln!(
            out,
            "  obstacle {i:<2} centre {:.0} m N, {:.0} m E, radius {} m (+{} m margin), {top}{drift}",
            o.center_ne_m.x, o.center_ne_m.y, o.radius_m, s.mpc.obstacle_margin_m
        );
    }
    let w = &s.wind;
    let _ = writeln!(
        out,
        "  wind        steady {:.1} m/s (N {:+.1}, E {:+.1}, D {:+.1}), gusts {} (seed {})",
        w.steady_ned_mps.norm(),
        w.steady_ned_mps.x,
        w.steady_ned_mps.y,
        w.steady_ned_mps.z,
        w.gusts,
        w.seed
    );
    let rates = &s.rates;
    let _ = writeln!(
        out,
        "  rates       physics {:.0} Hz (RK4), autopilot {:.0} Hz, MPC {:.0} Hz",
        1.0 / rates.physics_step_s,
        1.0 / rates.autopilot_period_s,
        1.0 / rates.mpc_period_s
    );
    let m = &s.mpc;
    let _ = writeln!(
        out,
        "  MPC         {}, Np {} x {} s ({} s ahead), Nu {}, Nc {}, d_min {} m, solver {}",
        m.mode,
        m.horizon,
        m.prediction_step_s,
        m.horizon as f64 * m.prediction_step_s,
        m.control_horizon,
        m.constraint_horizon,
        m.d_min_m,
        match m.qp_solver {
            shared::scenario::QpSolver::Clarabel =>
                format!("clarabel ({})", serde_name(&m.linear_solver)),
            shared::scenario::QpSolver::Riccati => serde_name(&m.qp_solver),
        }
    );
    match qps {
        [one] => {
            let _ = writeln!(
                out,
                "              one QP a cycle: {} variables, {} constraint rows",
                one.variables, one.constraints
            );
        }
        many => {
            let vars: Vec<String> = many.iter().map(|q| q.variables.to_string()).collect();
            let rows: Vec<String> = many.iter().map(|q| q.constraints.to_string()).collect();
            let _ = writeln!(
                out,
                "              {} QPs a cycle (one per aircraft): {} variables, {} constraint rows",
                many.len(),
                vars.join("/"),
                rows.join("/")
            );
        }
    }
    let p = &s.realtime.priorities;
    let pin = s.realtime.pin.map_or_else(
        || "not pinned".to_string(),
        |p| format!("pinned {},{},{}", p.sim, p.autopilot, p.mpc),
    );
    let _ = writeln!(
        out,
        "  realtime    --rt priorities sim {}, autopilot {}, mpc {}; {pin}",
        p.sim, p.autopilot, p.mpc
    );
    out
}

/// The first sentence of a scenario file's leading comment: its one-line description.
pub fn summary_line(text: &str) -> String {
    let comment: Vec<&str> = text
        .lines()
        .map_while(|l| l.trim_start().strip_prefix('#'))
        .map(str::trim)
        .take_while(|l| !l.is_empty())
        .collect();
    let joined = comment.join(" ");
    match joined.find(". ") {
        Some(end) => joined[..=end].to_string(),
        None => joined,
    }
}

/// `text` cut into lines of at most `width` characters at spaces (a longer word stands alone).
fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines = vec![String::new()];
    for word in text.split_whitespace() {
        let line = lines.last_mut().expect("never empty");
        if !line.is_empty() && line.len() + 1 + word.len() > width {
            lines.push(word.to_string());
        } else {
            if !line.is_empty() {
                line.push(' ');
            }
            line.push_str(word);
        }
    }
    lines
}

/// The text `formation scenarios` prints: every shipped scenario with its size and description.
pub fn list_shipped() -> Result<String, shared::shipped::LoadError> {
    let mut out = String::new();
    for (name, text) in shared::shipped::SHIPPED {
        let s = shared::shipped::load(name)?;
        let _ = writeln!(
            out,
            "{name:<12} {} aircraft, {} MPC, {:.0} s, {} obstacle{}, {} route{}",
            s.vehicles.len(),
            s.mpc.mode,
            s.duration_s,
            s.obstacles.len(),
            if s.obstacles.len() == 1 { "" } else { "s" },
            if s.route.is_closed() {
                "closed"
            } else {
                "open"
            },
            if name == shared::shipped::DEFAULT {
                " (the default)"
            } else {
                ""
            }
        );
        for line in wrap(&summary_line(text), 82) {
            let _ = writeln!(out, "             {line}");
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_scenario_is_described_with_its_qp_size() {
        let s = shared::shipped::load("triangle").unwrap();
        let qps = qp_sizes(&s).unwrap();
        // Centralized: one QP; 3 aircraft x (6 x Np states + 3 x Nu inputs) and the slacks.
        assert_eq!(qps.len(), 1);
        assert!(qps[0].variables > 3 * 6 * s.mpc.horizon);
        let text = describe(&s, &qps);
        assert!(
            text.contains("3 aircraft: a leader and 2 wingmen"),
            "{text}"
        );
        assert!(
            text.contains("triangle, spacing 35 m, leader_follower"),
            "{text}"
        );
        assert!(text.contains("obstacles   none"), "{text}");
        assert!(
            text.contains(&format!("{} variables", qps[0].variables)),
            "{text}"
        );
        assert!(text.contains("MPC 10 Hz"), "{text}");
    }

    #[test]
    fn decentralized_lists_one_qp_per_aircraft() {
        let mut s = shared::shipped::load("obstacles").unwrap();
        s.mpc.mode = shared::scenario::MpcMode::Decentralized;
        let qps = qp_sizes(&s).unwrap();
        assert_eq!(qps.len(), 3);
        let text = describe(&s, &qps);
        assert!(text.contains("3 QPs a cycle (one per aircraft)"), "{text}");
        assert_eq!(text.matches("  obstacle ").count(), s.obstacles.len());
    }

    #[test]
    fn the_summary_line_is_the_first_sentence_of_the_leading_comment() {
        let text = "# One two. Three\n# four.\n\nname = \"x\"\n";
        assert_eq!(summary_line(text), "One two.");
        assert_eq!(
            summary_line("# Only this\n# and that\nname = 1"),
            "Only this and that"
        );
        assert_eq!(summary_line("name = 1"), "");
        assert_eq!(wrap("aa bb cc", 5), ["aa bb", "cc"]);
        assert_eq!(wrap("toolongword x", 4), ["toolongword", "x"]);
    }

    #[test]
    fn every_shipped_scenario_is_listed() {
        let text = list_shipped().unwrap();
        for (name, _) in shared::shipped::SHIPPED {
            assert!(text.contains(name), "{name}: {text}");
        }
        assert!(text.contains("triangle     3 aircraft"), "{text}");
        assert!(text.contains("(the default)"));
    }
}
