//! The formation QP in stage form, for the Riccati interior point (`stage_qp`): the same
//! problem as [`FormationQp`](super::FormationQp) builds for clarabel, with every row on one
//! stage.
//!
//! Three rows of the sparse form reach across steps; extra states bring them into one stage:
//! - the climb rate under step k's command, `z'_k = a1 (z_c,k - z_k) + a2 xi_k`, becomes the
//!   state `r_{k+1}`, so the climb-rate rows of step k sit on stage k+1 with the state slack
//!   of step k+1 that they share with its airspeed and altitude rows;
//! - the previous climb rate becomes `rr_{k+1} = r_k` (the measured one at the start), so the
//!   vertical-acceleration rows `z'_k - z'_{k-1}` sit on stage k+1 too;
//! - past the control horizon the last free input is held: the stages after it have no inputs
//!   and carry the held input `uh` as state, priced once per stage as the sparse form prices it
//!   `Np - Nu + 1` times.
//!
//! Per aircraft the state is `(p_n, p_e, p_d, v_n, v_e, xi, r, rr)`, then `uh` on held stages;
//! the inputs are `(a_n, a_e, z_c)`. Stage 0 has no state: the start state is in its data.

use super::{
    ALTITUDE_COMMAND_WEIGHT, AgentPlan, MpcConfig, ProblemInput, ProblemShape, Tracking,
    XI_COMPONENT, altitude_loop_coefficients, altitude_loop_discrete, obstacle_row,
    separation_normal, state_weight, vertical_start,
};
use nalgebra::{Vector2, Vector3};
use stage_qp::{Entry, Row, Slack, Stage, StageQp};

/// The formation QP of one shape in stage form.
#[derive(Debug, Clone)]
pub struct StageForm {
    config: MpcConfig,
    shape: ProblemShape,
    pairs: Vec<(usize, usize)>,
}

const HORIZONTAL: usize = 2;
/// State components per aircraft without, and with, the held input.
const BASE_STATE: usize = 8;
const HELD_STATE: usize = 11;
const INPUT: usize = 3;
const XI: usize = XI_COMPONENT;
const RATE: usize = 6;
const PREVIOUS_RATE: usize = 7;
const HELD: usize = 8;

impl StageForm {
    /// The stage form of `shape`'s QP under `config`.
    pub fn new(config: MpcConfig, shape: ProblemShape) -> Self {
        let pairs = (0..shape.agents)
            .flat_map(|a| ((a + 1)..shape.agents).map(move |b| (a, b)))
            .collect();
        Self {
            config,
            shape,
            pairs,
        }
    }

    fn held(&self, k: usize) -> bool {
        k >= self.config.control_horizon && k < self.config.horizon
    }

    /// Inputs per aircraft at stage k.
    fn nu_agent(&self, k: usize) -> usize {
        if k < self.config.control_horizon {
            INPUT
        } else {
            0
        }
    }

    /// States per aircraft at stage k.
    fn nx_agent(&self, k: usize) -> usize {
        match k {
            0 => 0,
            _ if self.held(k) => HELD_STATE,
            _ => BASE_STATE,
        }
    }

    /// Index of aircraft `a`'s input `c` at stage k (`k < Nu`).
    fn u(&self, k: usize, a: usize, c: usize) -> usize {
        debug_assert!(k < self.config.control_horizon);
        INPUT * a + c
    }

    /// Index of aircraft `a`'s state `c` at stage k (`k >= 1`).
    fn x(&self, k: usize, a: usize, c: usize) -> usize {
        self.nu_agent(k) * self.shape.agents + self.nx_agent(k) * a + c
    }

    /// The variable holding aircraft `a`'s input `c` over step k: free or held.
    fn input(&self, k: usize, a: usize, c: usize) -> usize {
        if k < self.config.control_horizon {
            self.u(k, a, c)
        } else {
            self.x(k, a, HELD + c)
        }
    }

    /// The stage QP for `input` (whose sizes [`FormationQp`](super::FormationQp) has checked).
    pub fn build(&self, input: &ProblemInput) -> StageQp {
        let mut qp = StageQp::default();
        self.build_into(input, &mut qp);
        qp
    }

    /// Writes the stage QP for `input` into `qp` in place: after the first call for this shape
    /// every matrix, vector and row is overwritten where it is, and no memory is allocated.
    pub fn build_into(&self, input: &ProblemInput, qp: &mut StageQp) {
        let cfg = &self.config;
        let (np, dt) = (cfg.horizon, cfg.step_s);
        let agents = self.shape.agents;
        let (phi, gamma) = altitude_loop_discrete(
            cfg.altitude_loop_natural_frequency_rps,
            cfg.altitude_loop_damping,
            dt,
        );
        let (a1, a2) = altitude_loop_coefficients(
            cfg.altitude_loop_natural_frequency_rps,
            cfg.altitude_loop_damping,
        );
        qp.stages.truncate(np + 1);
        for k in 0..=np {
            let nu = self.nu_agent(k) * agents;
            let nx = self.nx_agent(k) * agents;
            let nx_next = if k < np {
                self.nx_agent(k + 1) * agents
            } else {
                0
            };
            if qp.stages.len() == k {
                qp.stages.push(Stage::new(nu, nx, nx_next));
            }
            let s = &mut qp.stages[k];
            if (s.nu, s.nx, s.offset.len()) != (nu, nx, nx_next) {
                *s = Stage::new(nu, nx, nx_next);
            }
            s.hessian.as_mut_slice().fill(0.0);
            s.gradient.as_mut_slice().fill(0.0);
            s.offset.as_mut_slice().fill(0.0);
            s.dynamics.clear();
            s.slacks.clear();
            if k < np {
                self.dynamics(s, k, input, (phi, gamma), (a1, a2));
            }
            self.cost(s, k, input);
            let rows = self.rows(s, k, input);
            s.rows.truncate(rows);
        }
    }

    fn dynamics(
        &self,
        s: &mut Stage,
        k: usize,
        input: &ProblemInput,
        (phi, gamma): (nalgebra::Matrix2<f64>, Vector2<f64>),
        (a1, a2): (f64, f64),
    ) {
        let dt = self.config.step_s;
        let nxa_next = self.nx_agent(k + 1);
        for (a, ag) in input.agents.iter().enumerate() {
            let next = |c: usize| nxa_next * a + c;
            let mut push = |row: usize, col: usize, value: f64| {
                s.dynamics.push(Entry { row, col, value });
            };
            let (z0, xi0) = vertical_start(&self.config, ag);
            for c in 0..HORIZONTAL {
                let u = self.input(k, a, c);
                push(next(c), u, 0.5 * dt * dt);
                push(next(3 + c), u, dt);
                if k == 0 {
                    s.offset[next(c)] = ag.position_ned_m[c] + dt * ag.velocity_ned_mps[c];
                    s.offset[next(3 + c)] = ag.velocity_ned_mps[c];
                } else {
                    push(next(c), self.x(k, a, c), 1.0);
                    push(next(c), self.x(k, a, 3 + c), dt);
                    push(next(3 + c), self.x(k, a, 3 + c), 1.0);
                }
            }
            let zc = self.input(k, a, 2);
            for (r, var) in [(0, 2), (1, XI)] {
                push(next(var), zc, gamma[r]);
                if k == 0 {
                    s.offset[next(var)] = phi[(r, 0)] * z0 + phi[(r, 1)] * xi0;
                } else {
                    push(next(var), self.x(k, a, 2), phi[(r, 0)]);
                    push(next(var), self.x(k, a, XI), phi[(r, 1)]);
                }
            }
            // The climb rate under this step's command, and the one before it.
            push(next(RATE), zc, a1);
            if k == 0 {
                s.offset[next(RATE)] = -a1 * z0 + a2 * xi0;
                s.offset[next(PREVIOUS_RATE)] = ag.velocity_ned_mps.z;
            } else {
                push(next(RATE), self.x(k, a, 2), -a1);
                push(next(RATE), self.x(k, a, XI), a2);
                push(next(PREVIOUS_RATE), self.x(k, a, RATE), 1.0);
            }
            if self.held(k + 1) {
                for c in 0..INPUT {
                    push(next(HELD + c), self.input(k, a, c), 1.0);
                }
            }
        }
    }

    fn cost(&self, s: &mut Stage, k: usize, input: &ProblemInput) {
        let cfg = &self.config;
        let add = |s: &mut Stage, i: usize, j: usize, v: f64| {
            s.hessian[(i, j)] += v;
            if i != j {
                s.hessian[(j, i)] += v;
            }
        };
        if k >= 1 {
            for (a, ag) in input.agents.iter().enumerate() {
                // Position and horizontal velocity are scored; the integral state (XI) is not.
                for c in 0..XI {
                    let w2 = 2.0 * state_weight(cfg, k, c);
                    let i = self.x(k, a, c);
                    add(s, i, i, w2);
                    match &ag.tracking {
                        Tracking::Absolute {
                            positions,
                            velocities,
                        } => {
                            let r = if c < 3 {
                                positions[k - 1][c]
                            } else {
                                velocities[k - 1][c - 3]
                            };
                            s.gradient[i] -= w2 * r;
                        }
                        Tracking::Relative {
                            leader,
                            offsets,
                            offset_rates,
                        } => {
                            let o = if c < 3 {
                                offsets[k - 1][c]
                            } else {
                                offset_rates[k - 1][c - 3]
                            };
                            let l = self.x(k, *leader, c);
                            add(s, l, l, w2);
                            add(s, i, l, -w2);
                            s.gradient[i] -= w2 * o;
                            s.gradient[l] += w2 * o;
                        }
                    }
                }
            }
        }
        if k < cfg.horizon {
            for (a, ag) in input.agents.iter().enumerate() {
                for c in 0..HORIZONTAL {
                    let i = self.input(k, a, c);
                    add(s, i, i, 2.0 * cfg.weight_acceleration);
                }
                let i = self.input(k, a, 2);
                add(s, i, i, 2.0 * ALTITUDE_COMMAND_WEIGHT);
                let j = k.min(cfg.control_horizon - 1);
                s.gradient[i] -= 2.0 * ALTITUDE_COMMAND_WEIGHT * ag.linearisation_positions[j].z;
            }
        }
    }

    /// Writes stage k's rows over `s.rows` in order (reusing each row's memory); returns how
    /// many there are.
    fn rows(&self, s: &mut Stage, k: usize, input: &ProblemInput) -> usize {
        let cfg = &self.config;
        let np = cfg.horizon;
        let wind_h = Vector2::new(input.wind_ned_mps.x, input.wind_ned_mps.y);
        let mut at = 0;
        let mut row = |s: &mut Stage, coefs: &[(usize, f64)], bound: f64, slack: Option<usize>| {
            if let Some(r) = s.rows.get_mut(at) {
                r.coefs.clear();
                r.coefs.extend_from_slice(coefs);
                r.bound = bound;
                r.slack = slack;
            } else {
                s.rows.push(Row {
                    coefs: coefs.to_vec(),
                    bound,
                    slack,
                });
            }
            at += 1;
        };
        let slack = Slack {
            linear: cfg.slack_penalty,
            quadratic: 1e-6,
        };
        if k >= 1 {
            // One state slack per aircraft: its airspeed and altitude band at step k, and the
            // climb-rate rows of step k-1.
            for (a, ag) in input.agents.iter().enumerate() {
                s.slacks.push(slack);
                let sl = Some(a);
                let d = ag.linearisation_directions[k];
                let d_wind = d.dot(&wind_h);
                let (vn, ve, pd) = (self.x(k, a, 3), self.x(k, a, 4), self.x(k, a, 2));
                row(
                    s,
                    &[(vn, d.x), (ve, d.y)],
                    cfg.airspeed_max_mps + d_wind,
                    sl,
                );
                row(
                    s,
                    &[(vn, -d.x), (ve, -d.y)],
                    -(cfg.airspeed_min_mps + d_wind),
                    sl,
                );
                row(s, &[(pd, -1.0)], cfg.altitude_max_m, sl);
                row(s, &[(pd, 1.0)], -cfg.altitude_min_m, sl);
                let (r, rr) = (self.x(k, a, RATE), self.x(k, a, PREVIOUS_RATE));
                for sign in [1.0, -1.0] {
                    row(s, &[(r, sign)], cfg.climb_rate_max_mps, sl);
                }
                let step_change = cfg.vertical_accel_max_mps2 * cfg.step_s;
                for sign in [1.0, -1.0] {
                    row(s, &[(r, sign), (rr, -sign)], step_change, sl);
                }
            }
        }
        if k < np {
            for (a, ag) in input.agents.iter().enumerate() {
                let d = ag.linearisation_directions[k];
                let n = Vector2::new(-d.y, d.x);
                let (an, ae) = (self.input(k, a, 0), self.input(k, a, 1));
                for (dir, limit) in [
                    (n, cfg.lateral_accel_max_mps2),
                    (d, cfg.along_accel_max_mps2),
                ] {
                    row(s, &[(an, dir.x), (ae, dir.y)], limit, None);
                    row(s, &[(an, -dir.x), (ae, -dir.y)], limit, None);
                }
                if k < cfg.control_horizon {
                    let zc = self.u(k, a, 2);
                    let (z0, _) = vertical_start(cfg, ag);
                    for sign in [1.0, -1.0] {
                        if k == 0 {
                            row(s, &[(zc, sign)], cfg.altitude_band_m + sign * z0, None);
                        } else {
                            row(
                                s,
                                &[(zc, sign), (self.x(k, a, 2), -sign)],
                                cfg.altitude_band_m,
                                None,
                            );
                        }
                    }
                }
            }
        }
        if k >= 1 && k <= cfg.constraint_horizon {
            let activation = cfg.activation_distance_m;
            let pos = |a: usize, c: usize| self.x(k, a, c);
            for &(i, j) in &self.pairs {
                let pi = input.agents[i].linearisation_positions[k - 1];
                let pj = input.agents[j].linearisation_positions[k - 1];
                let n = separation_normal(&(pi - pj), activation);
                let mut coefs = [(0, 0.0); 6];
                for c in 0..3 {
                    let coef = n.map_or(0.0, |n| n[c]);
                    coefs[2 * c] = (pos(i, c), -coef);
                    coefs[2 * c + 1] = (pos(j, c), coef);
                }
                s.slacks.push(slack);
                let bound = if n.is_some() {
                    -cfg.separation_min_m
                } else {
                    0.0
                };
                row(s, &coefs, bound, Some(s.slacks.len() - 1));
            }
            for a in 0..self.shape.agents {
                let pa = input.agents[a].linearisation_positions[k - 1];
                for neighbour in &input.neighbours {
                    let pn: Vector3<f64> = neighbour.path[k - 1];
                    let n = separation_normal(&(pa - pn), activation + neighbour.margin_m);
                    let coefs: [(usize, f64); 3] =
                        std::array::from_fn(|c| (pos(a, c), -n.map_or(0.0, |n| n[c])));
                    s.slacks.push(slack);
                    let d_min = cfg.separation_min_m + neighbour.margin_m;
                    let bound = n.map_or(0.0, |n| -d_min - n.dot(&pn));
                    row(s, &coefs, bound, Some(s.slacks.len() - 1));
                }
                for obstacle in &input.obstacles {
                    let (m, bound) = obstacle_row(cfg, obstacle, &pa, k)
                        .map_or((Vector2::zeros(), 0.0), |(m, b)| (m, b));
                    let coefs: [(usize, f64); 2] = std::array::from_fn(|c| (pos(a, c), -m[c]));
                    s.slacks.push(slack);
                    row(s, &coefs, bound, Some(s.slacks.len() - 1));
                }
            }
        }
        at
    }
}

impl StageForm {
    /// Each aircraft's planned positions at steps 1..=Np from the solved stage variables
    /// (`stage(k)` gives stage k's `[u; x]`).
    pub fn positions<'a>(&self, stage: impl Fn(usize) -> &'a [f64]) -> Vec<Vec<Vector3<f64>>> {
        (0..self.shape.agents)
            .map(|a| {
                (1..=self.config.horizon)
                    .map(|k| {
                        let v = stage(k);
                        Vector3::from_fn(|c, _| v[self.x(k, a, c)])
                    })
                    .collect()
            })
            .collect()
    }

    /// Every aircraft's plan from the solved stage variables (`stage(k)`) and slacks
    /// (`slacks(k)`), written into `plans` (one per agent, their storage reused), with the
    /// largest separation or obstacle slack (m) and the largest state slack: what
    /// [`FormationQp::solve`](super::FormationQp::solve) reports.
    pub fn plans_into<'a>(
        &self,
        input: &ProblemInput,
        stage: impl Fn(usize) -> &'a [f64],
        slacks: impl Fn(usize) -> &'a [f64],
        plans: &mut [AgentPlan],
    ) -> (f64, f64) {
        let np = self.config.horizon;
        for ((a, ag), plan) in input.agents.iter().enumerate().zip(plans.iter_mut()) {
            plan.write(
                &self.config,
                ag,
                |k, c| stage(k)[self.x(k, a, c)],
                |k, c| stage(k)[self.input(k, a, c)],
            );
        }
        let agents = self.shape.agents;
        let (mut keep_out, mut state) = (0.0f64, 0.0f64);
        for k in 1..=np {
            for (j, &v) in slacks(k).iter().enumerate() {
                if j < agents {
                    state = state.max(v);
                } else {
                    keep_out = keep_out.max(v);
                }
            }
        }
        (keep_out, state)
    }

    /// Aircraft `a`'s horizontal input over step 0 (north, east; m/s^2).
    pub fn first_input(&self, stage0: &[f64], a: usize) -> Vector2<f64> {
        Vector2::new(stage0[self.u(0, a, 0)], stage0[self.u(0, a, 1)])
    }
}
