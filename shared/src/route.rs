//! The reference trajectory: a horizontal path of straight lines and circular arcs, an altitude
//! profile along it and a speed on each piece, sampled by time.
//!
//! Three ways to build one:
//!
//! - [`Route::from_waypoints`]: straight legs between waypoints, joined at each interior waypoint
//!   (every waypoint, if the route is closed) by a circular fillet of the given radius tangent to
//!   both legs: the classic Dubins-style fillet of Beard & McLain, "Small Unmanned Aircraft",
//!   section 11.2. The fillet cuts the corner, so the aircraft passes inside the waypoint, at the
//!   fillet's midpoint.
//! - [`Route::racetrack`]: two parallel straights joined by two semicircles.
//! - [`Route::figure_eight`]: two tangent circles flown in opposite directions.
//!
//! Conventions: NED, course measured clockwise from north (`atan2(east, north)`), a positive course
//! rate is a right (clockwise, seen from above) turn.
//!
//! Two timings. As built, each piece's speed is a horizontal speed over the ground along the
//! path: the reference keeps a timetable, and in wind the aircraft fly whatever airspeed it asks
//! (the waypoint field is called `airspeed_mps` because in still air, at the climb rates a route
//! allows, the two are the same). [`Route::at_airspeed`] re-times the same path as flown: each
//! piece's speed is an airspeed, and the reference advances at the ground speed that airspeed
//! and a steady wind give on its course, so it is slower upwind, faster downwind, and changes
//! speed through every turn.
//!
//! The route is a function of time: on a timetable speed is piecewise constant, so time maps to
//! arc length piecewise linearly; at airspeed the straights keep one ground speed each and the
//! arcs follow a clock of ticks (a cubic Hermite in time between them). [`Route::at_time`] gives
//! position, velocity, course and course rate. The
//! altitude is piecewise linear in arc length with a knot at the point of closest approach to each
//! waypoint, so the vertical rate is constant between knots and changes only at knots and where
//! the speed changes.

use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI, TAU};
use thiserror::Error;

/// A waypoint of a route: where to pass (horizontally, the fillet passes inside the corner), at
/// what altitude and how fast.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// North of the origin (m).
    pub north_m: f64,
    /// East of the origin (m).
    pub east_m: f64,
    /// Altitude above the origin (m, positive up).
    pub altitude_m: f64,
    /// Speed of the leg that ends at this waypoint, and of the fillet at it (m/s).
    pub airspeed_mps: f64,
}

/// The reference at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RoutePoint {
    /// Position north, east, down (m); down = -altitude.
    pub position_ned_m: Vector3<f64>,
    /// Velocity: horizontal tangent times the ground speed, plus the vertical (down) rate (m/s).
    pub velocity_ned_mps: Vector3<f64>,
    /// Course over ground, `atan2(east rate, north rate)`, in (-pi, pi] (rad).
    pub course_rad: f64,
    /// Course rate: +v/R on right (clockwise) arcs, -v/R on left arcs, 0 on straights (rad/s).
    pub course_rate_rps: f64,
    /// Horizontal speed along the path (m/s).
    pub speed_mps: f64,
    /// Horizontal arc length from the start (m); unwrapped, it keeps growing on closed routes.
    pub arc_length_m: f64,
}

/// A route that cannot be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RouteError {
    /// Too few waypoints: two for an open route, three for a closed one.
    #[error("a {kind} route needs at least {needed} waypoints, got {got}")]
    TooFewWaypoints {
        /// `open` or `closed`.
        kind: &'static str,
        /// The minimum.
        needed: usize,
        /// The number given.
        got: usize,
    },
    /// A number is NaN or infinite.
    #[error("`{field}` is not a finite number")]
    NotFinite {
        /// The parameter, e.g. `waypoints[2].altitude_m`.
        field: String,
    },
    /// A number that must be positive is not.
    #[error("`{field}` must be positive, got {value}")]
    NotPositive {
        /// The parameter.
        field: String,
        /// The value given.
        value: f64,
    },
    /// A number that must not be negative is.
    #[error("`{field}` must not be negative, got {value}")]
    Negative {
        /// The parameter.
        field: String,
        /// The value given.
        value: f64,
    },
    /// Two consecutive waypoints are at the same horizontal position, so the leg between them has
    /// no direction.
    #[error("waypoints {first} and {second} coincide horizontally")]
    CoincidentWaypoints {
        /// The first of the two.
        first: usize,
        /// The second.
        second: usize,
    },
    /// The route doubles back on itself at a waypoint; no fillet turns through 180 degrees.
    #[error("the route reverses direction at waypoint {waypoint}; no fillet can turn 180 degrees")]
    Reversal {
        /// The waypoint.
        waypoint: usize,
    },
    /// The fillets at the two ends of a leg need more of it than it has (they would overlap).
    #[error(
        "the leg from waypoint {from} to waypoint {to} is {available_m:.1} m long but its turn \
         fillets need {needed_m:.1} m of it; move the waypoints apart or reduce the turn radius"
    )]
    LegTooShort {
        /// The leg's first waypoint.
        from: usize,
        /// The leg's last waypoint.
        to: usize,
        /// Length the two fillets take from the leg (m).
        needed_m: f64,
        /// The leg's length (m).
        available_m: f64,
    },
    /// A route timed at airspeed in a wind at least as fast as some piece's airspeed: heading
    /// into it the aircraft would stand still or fly backwards over the ground.
    #[error(
        "a steady wind of {wind_mps:.1} m/s is not slower than the route's airspeed of \
         {airspeed_mps} m/s: flown into it, the aircraft would make no way over the ground"
    )]
    WindTooStrong {
        /// Horizontal wind speed (m/s).
        wind_mps: f64,
        /// The airspeed (m/s).
        airspeed_mps: f64,
    },
    /// The sizes overflow (or underflow to nothing): the route's length or duration is not a
    /// positive finite number.
    #[error(
        "the route's length ({length_m} m) or duration ({duration_s} s) is not a positive finite \
         number; are the distances or speeds absurdly large or small?"
    )]
    Degenerate {
        /// Length of one pass or lap (m).
        length_m: f64,
        /// Duration of one pass or lap (s).
        duration_s: f64,
    },
}

impl RouteError {
    /// The waypoint the error is about, where there is one (for locating it in a file).
    pub fn waypoint(&self) -> Option<usize> {
        match self {
            RouteError::CoincidentWaypoints { second, .. } => Some(*second),
            RouteError::Reversal { waypoint } => Some(*waypoint),
            RouteError::LegTooShort { to, .. } => Some(*to),
            _ => None,
        }
    }
}

/// One horizontal piece of the path.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
enum Shape {
    /// A straight line from `start_ne_m` along the unit vector `direction`.
    Line {
        start_ne_m: Vector2<f64>,
        direction: Vector2<f64>,
    },
    /// A circular arc. Angles are those of the radius vector from the centre, measured like a
    /// course (clockwise from north); a positive `sweep_rad` runs clockwise (a right turn).
    Arc {
        center_ne_m: Vector2<f64>,
        radius_m: f64,
        start_angle_rad: f64,
        sweep_rad: f64,
    },
}

/// A piece of the path with its place along the route.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
struct Piece {
    shape: Shape,
    /// Horizontal length (m).
    length_m: f64,
    /// Ground speed along it (m/s); on a piece timed by `ticks`, the fastest it reaches.
    speed_mps: f64,
    /// The airspeed it is flown at, on a route timed at airspeed (m/s).
    airspeed_mps: Option<f64>,
    /// On a route timed at airspeed, an arc's clock: `ticks[first..last]` of [`Route::ticks`],
    /// whose ground speed changes as the turn sweeps the wind. `None`: constant `speed_mps`.
    ticks: Option<(usize, usize)>,
    /// Arc length at its start (m).
    start_s_m: f64,
    /// Time at its start (s).
    start_t_s: f64,
    /// The waypoint whose fillet this is (arcs of waypoint routes only).
    waypoint: Option<usize>,
}

/// A point of the clock of an arc flown at airspeed: `u_m` along the piece is reached `t_s` after
/// its start, at ground speed `v_mps`. Between ticks, arc length is the cubic Hermite
/// interpolant of these values in time, so position and velocity are continuous.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
struct Tick {
    u_m: f64,
    t_s: f64,
    v_mps: f64,
}

/// The clock of an arc timed at airspeed ticks at least once per this much of turn (rad): a
/// quarter of a degree, over which the ground speed changes by at most 0.44 % of the wind. With
/// 12 m/s of wind the interpolated ground speed then holds the airspeed to 1e-7 m/s (at 1 deg it
/// was 1e-6).
const TICK_RAD: f64 = PI / 720.0;

/// The ground speed along the unit tangent `t` of an aircraft flying horizontal airspeed
/// `airspeed_mps` in the horizontal wind `w`, crabbed so that its track is `t`: the wind along the
/// track plus what is left of the airspeed once the crosswind is cancelled,
/// `w.t + sqrt(Va^2 - (w.n)^2)` (Beard & McLain, section 10.1, the wind triangle).
fn ground_speed(w: Vector2<f64>, airspeed_mps: f64, t: Vector2<f64>) -> f64 {
    let cross = w.dot(&right_of(t));
    w.dot(&t)
        + (airspeed_mps * airspeed_mps - cross * cross)
            .max(0.0)
            .sqrt()
}

/// The point of an arc's clock `tau_s` after its start: arc length along the piece, clamped to
/// `[0, length_m]`, and its rate (the ground speed).
fn on_clock(ticks: &[Tick], tau_s: f64, length_m: f64) -> (f64, f64) {
    if ticks.len() < 2 {
        return (0.0, ticks.first().map_or(0.0, |t| t.v_mps));
    }
    let k = ticks
        .partition_point(|tick| tick.t_s <= tau_s)
        .clamp(1, ticks.len() - 1);
    let (a, b) = (ticks[k - 1], ticks[k]);
    let h = b.t_s - a.t_s;
    if h.is_nan() || h <= 0.0 {
        return (b.u_m.clamp(0.0, length_m), b.v_mps);
    }
    let x = ((tau_s - a.t_s) / h).clamp(0.0, 1.0);
    let (x2, x3) = (x * x, x * x * x);
    let u = (2.0 * x3 - 3.0 * x2 + 1.0) * a.u_m
        + (x3 - 2.0 * x2 + x) * h * a.v_mps
        + (3.0 * x2 - 2.0 * x3) * b.u_m
        + (x3 - x2) * h * b.v_mps;
    let rate = (6.0 * x2 - 6.0 * x) * (a.u_m - b.u_m) / h
        + (3.0 * x2 - 4.0 * x + 1.0) * a.v_mps
        + (3.0 * x2 - 2.0 * x) * b.v_mps;
    (u.clamp(0.0, length_m), rate)
}

/// A knot of the altitude profile.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
struct Knot {
    /// Arc length (m); on closed routes the first and last knots may lie outside [0, lap].
    s_m: f64,
    altitude_m: f64,
    waypoint: Option<usize>,
}

/// A reference trajectory: horizontal pieces (lines and circular arcs) each flown at a constant
/// speed, a piecewise-linear altitude profile, and whether the route is a closed circuit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Route {
    pieces: Vec<Piece>,
    /// The clocks of the pieces timed at airspeed, in order (see [`Tick`]).
    ticks: Vec<Tick>,
    /// The steady wind a route timed at airspeed is timed in; `None`: timed at ground speed.
    wind_ne_mps: Option<Vector2<f64>>,
    /// Altitude knots in increasing arc length, covering [0, lap_length_m].
    profile: Vec<Knot>,
    lap_length_m: f64,
    lap_duration_s: f64,
    closed: bool,
}

/// A fillet or straight shorter than this is left out (m); far below any length that matters to
/// an aircraft, far above rounding error at kilometre scales.
const MIN_PIECE_M: f64 = 1e-9;

/// Two waypoints closer than this horizontally count as coinciding (m).
const COINCIDENT_M: f64 = 1e-6;

/// Turns smaller than this need no fillet (rad).
const STRAIGHT_RAD: f64 = 1e-12;

/// `angle_rad` wrapped into (-pi, pi].
pub fn wrap_pi(angle_rad: f64) -> f64 {
    let a = (angle_rad + PI).rem_euclid(TAU) - PI;
    // rem_euclid maps to [-pi, pi); report the half-turn as +pi.
    if a <= -PI { a + TAU } else { a }
}

fn angle_of(v: Vector2<f64>) -> f64 {
    v.y.atan2(v.x)
}

/// The unit vector pointing along a course.
fn along(course_rad: f64) -> Vector2<f64> {
    let (s, c) = course_rad.sin_cos();
    Vector2::new(c, s)
}

/// The unit vector 90 degrees to the right of `d`.
fn right_of(d: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-d.y, d.x)
}

fn finite(field: &str, value: f64) -> Result<f64, RouteError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(RouteError::NotFinite {
            field: field.to_string(),
        })
    }
}

fn positive(field: &str, value: f64) -> Result<f64, RouteError> {
    finite(field, value)?;
    if value > 0.0 {
        Ok(value)
    } else {
        Err(RouteError::NotPositive {
            field: field.to_string(),
            value,
        })
    }
}

fn non_negative(field: &str, value: f64) -> Result<f64, RouteError> {
    finite(field, value)?;
    if value >= 0.0 {
        Ok(value)
    } else {
        Err(RouteError::Negative {
            field: field.to_string(),
            value,
        })
    }
}

/// Collects pieces in order, keeping the running arc length and time.
struct Builder {
    pieces: Vec<Piece>,
    s_m: f64,
    t_s: f64,
}

impl Builder {
    fn new() -> Self {
        Self {
            pieces: Vec::new(),
            s_m: 0.0,
            t_s: 0.0,
        }
    }

    fn push(&mut self, shape: Shape, length_m: f64, speed_mps: f64, waypoint: Option<usize>) {
        if length_m <= MIN_PIECE_M {
            return;
        }
        self.pieces.push(Piece {
            shape,
            length_m,
            speed_mps,
            airspeed_mps: None,
            ticks: None,
            start_s_m: self.s_m,
            start_t_s: self.t_s,
            waypoint,
        });
        self.s_m += length_m;
        self.t_s += length_m / speed_mps;
    }

    fn line(&mut self, start_ne_m: Vector2<f64>, direction: Vector2<f64>, length_m: f64, v: f64) {
        self.push(
            Shape::Line {
                start_ne_m,
                direction,
            },
            length_m,
            v,
            None,
        );
    }

    fn arc(
        &mut self,
        center_ne_m: Vector2<f64>,
        radius_m: f64,
        start_angle_rad: f64,
        sweep_rad: f64,
        v: f64,
        waypoint: Option<usize>,
    ) {
        self.push(
            Shape::Arc {
                center_ne_m,
                radius_m,
                start_angle_rad,
                sweep_rad,
            },
            radius_m * sweep_rad.abs(),
            v,
            waypoint,
        );
    }

    fn finish(self, profile: Vec<Knot>, closed: bool) -> Result<Route, RouteError> {
        let sane = |x: f64| x.is_finite() && x > 0.0;
        let profile_ok = profile
            .iter()
            .all(|k| k.s_m.is_finite() && k.altitude_m.is_finite());
        if !(sane(self.s_m) && sane(self.t_s) && profile_ok) {
            return Err(RouteError::Degenerate {
                length_m: self.s_m,
                duration_s: self.t_s,
            });
        }
        Ok(Route {
            lap_length_m: self.s_m,
            lap_duration_s: self.t_s,
            pieces: self.pieces,
            ticks: Vec::new(),
            wind_ne_mps: None,
            profile,
            closed,
        })
    }
}

/// Where a piece puts the aircraft `u_m` metres along it: horizontal position, course and signed
/// curvature (1/m, positive clockwise).
fn eval_shape(shape: &Shape, u_m: f64) -> (Vector2<f64>, f64, f64) {
    match *shape {
        Shape::Line {
            start_ne_m,
            direction,
        } => (
            start_ne_m + direction * u_m,
            wrap_pi(angle_of(direction)),
            0.0,
        ),
        Shape::Arc {
            center_ne_m,
            radius_m,
            start_angle_rad,
            sweep_rad,
        } => {
            let sign = if sweep_rad >= 0.0 { 1.0 } else { -1.0 };
            let theta = start_angle_rad + sign * u_m / radius_m;
            // Moving with increasing angle is clockwise; the tangent is 90 degrees ahead of the
            // radius vector, behind it when running anticlockwise.
            (
                center_ne_m + along(theta) * radius_m,
                wrap_pi(theta + sign * FRAC_PI_2),
                sign / radius_m,
            )
        }
    }
}

impl Route {
    /// Straight legs between waypoints joined by tangent circular fillets of radius
    /// `turn_radius_m` at every interior waypoint (at every waypoint, the last joined back to the
    /// first, if `closed`).
    ///
    /// The leg that ends at waypoint i+1 and the fillet at waypoint i+1 fly at waypoint i+1's
    /// airspeed, so on an open route the first waypoint's airspeed is not used. The altitude is
    /// linear in arc length between knots at the point of closest approach to each waypoint (the
    /// fillet's midpoint, or the waypoint itself at the ends of an open route and where the route
    /// runs straight through). An open route starts at the first waypoint; a closed one starts
    /// where the fillet at the first waypoint ends, at the beginning of the leg to the second.
    pub fn from_waypoints(
        waypoints: &[Waypoint],
        turn_radius_m: f64,
        closed: bool,
    ) -> Result<Route, RouteError> {
        let n = waypoints.len();
        let needed = if closed { 3 } else { 2 };
        if n < needed {
            return Err(RouteError::TooFewWaypoints {
                kind: if closed { "closed" } else { "open" },
                needed,
                got: n,
            });
        }
        let radius = positive("turn_radius_m", turn_radius_m)?;
        for (i, w) in waypoints.iter().enumerate() {
            finite(&format!("waypoints[{i}].north_m"), w.north_m)?;
            finite(&format!("waypoints[{i}].east_m"), w.east_m)?;
            finite(&format!("waypoints[{i}].altitude_m"), w.altitude_m)?;
            positive(&format!("waypoints[{i}].airspeed_mps"), w.airspeed_mps)?;
        }
        let p: Vec<Vector2<f64>> = waypoints
            .iter()
            .map(|w| Vector2::new(w.north_m, w.east_m))
            .collect();
        // Leg k runs from waypoint k to waypoint k+1 (mod n when closed).
        let leg_count = if closed { n } else { n - 1 };
        let mut dir = Vec::with_capacity(leg_count);
        let mut len = Vec::with_capacity(leg_count);
        for k in 0..leg_count {
            let d = p[(k + 1) % n] - p[k];
            let l = d.norm();
            if l.is_nan() || l < COINCIDENT_M {
                return Err(RouteError::CoincidentWaypoints {
                    first: k,
                    second: (k + 1) % n,
                });
            }
            dir.push(d / l);
            len.push(l);
        }
        // Turn at each waypoint: signed angle from the incoming to the outgoing leg (positive
        // right), and the tangent length R tan(|turn| / 2) the fillet takes from each leg.
        let mut turn = vec![0.0; n];
        let mut tangent = vec![0.0; n];
        for i in 0..n {
            let (incoming, outgoing) = match (closed, i) {
                (true, 0) => (leg_count - 1, 0),
                (true, _) => (i - 1, i),
                (false, 0) => continue,
                (false, i) if i == n - 1 => continue,
                (false, _) => (i - 1, i),
            };
            let delta = wrap_pi(angle_of(dir[outgoing]) - angle_of(dir[incoming]));
            if delta.abs() >= PI - 1e-9 {
                return Err(RouteError::Reversal { waypoint: i });
            }
            if delta.abs() > STRAIGHT_RAD {
                turn[i] = delta;
                tangent[i] = radius * (delta.abs() / 2.0).tan();
            }
        }
        for k in 0..leg_count {
            let to = (k + 1) % n;
            let needed_m = tangent[k] + tangent[to];
            // Relative slack for rounding, so that exactly tangent fillets are accepted.
            if needed_m > len[k] * (1.0 + 1e-9) {
                return Err(RouteError::LegTooShort {
                    from: k,
                    to,
                    needed_m,
                    available_m: len[k],
                });
            }
        }

        let mut b = Builder::new();
        let mut knots = Vec::with_capacity(n + 2);
        if !closed {
            knots.push(Knot {
                s_m: 0.0,
                altitude_m: waypoints[0].altitude_m,
                waypoint: Some(0),
            });
        }
        for k in 0..leg_count {
            let to = (k + 1) % n;
            let v = waypoints[to].airspeed_mps;
            let start = p[k] + dir[k] * tangent[k];
            b.line(start, dir[k], len[k] - tangent[k] - tangent[to], v);
            let is_end = !closed && to == n - 1;
            if is_end {
                continue;
            }
            let delta = turn[to];
            if delta == 0.0 {
                knots.push(Knot {
                    s_m: b.s_m,
                    altitude_m: waypoints[to].altitude_m,
                    waypoint: Some(to),
                });
                continue;
            }
            let entry = p[to] - dir[k] * tangent[to];
            let sign = delta.signum();
            let center = entry + right_of(dir[k]) * (sign * radius);
            knots.push(Knot {
                s_m: b.s_m + radius * delta.abs() / 2.0,
                altitude_m: waypoints[to].altitude_m,
                waypoint: Some(to),
            });
            b.arc(center, radius, angle_of(entry - center), delta, v, Some(to));
        }
        let lap = b.s_m;
        if closed {
            // Periodic profile: repeat the last knot one lap earlier and the first one lap later,
            // so that every arc length in [0, lap] lies between two knots.
            if let (Some(&first), Some(&last)) = (knots.first(), knots.last()) {
                knots.insert(
                    0,
                    Knot {
                        s_m: last.s_m - lap,
                        ..last
                    },
                );
                knots.push(Knot {
                    s_m: first.s_m + lap,
                    ..first
                });
            }
        } else {
            knots.push(Knot {
                s_m: lap,
                altitude_m: waypoints[n - 1].altitude_m,
                waypoint: Some(n - 1),
            });
        }
        b.finish(knots, closed)
    }

    /// A racetrack: two straights of `straight_length_m` parallel to `heading_rad`, a turn radius
    /// apart on either side of `center_ne_m`, joined by two semicircles; level and at one speed.
    ///
    /// The route starts at the beginning of the straight flown along `heading_rad`, which lies to
    /// the left of the centre for a `clockwise` (right-turning) circuit and to the right otherwise.
    /// A zero straight length gives a circle.
    pub fn racetrack(
        center_ne_m: [f64; 2],
        heading_rad: f64,
        straight_length_m: f64,
        turn_radius_m: f64,
        altitude_m: f64,
        speed_mps: f64,
        clockwise: bool,
    ) -> Result<Route, RouteError> {
        let c = Vector2::new(
            finite("center_ne_m[0]", center_ne_m[0])?,
            finite("center_ne_m[1]", center_ne_m[1])?,
        );
        let h = along(finite("heading_rad", heading_rad)?);
        let straight = non_negative("straight_length_m", straight_length_m)?;
        let radius = positive("turn_radius_m", turn_radius_m)?;
        let altitude = finite("altitude_m", altitude_m)?;
        let v = positive("speed_mps", speed_mps)?;
        let r = right_of(h);
        // The centre of a right turn is to the right of the straight before it.
        let (side, sweep) = if clockwise { (-1.0, PI) } else { (1.0, -PI) };
        let half = h * (straight / 2.0);
        let mut b = Builder::new();
        b.line(c - half + r * (side * radius), h, straight, v);
        b.arc(c + half, radius, angle_of(r * side), sweep, v, None);
        b.line(c + half - r * (side * radius), -h, straight, v);
        b.arc(c - half, radius, angle_of(-r * side), sweep, v, None);
        let profile = level_profile(altitude, b.s_m);
        b.finish(profile, true)
    }

    /// A figure-eight: two tangent circles of `loop_radius_m` centred either side of
    /// `center_ne_m` along the normal to `heading_rad`, flown in opposite directions so that the
    /// course is smooth where they touch; level and at one speed.
    ///
    /// The route starts at the crossing, on course `heading_rad`, into the right-hand
    /// (clockwise) loop, then flies the left-hand loop anticlockwise.
    pub fn figure_eight(
        center_ne_m: [f64; 2],
        heading_rad: f64,
        loop_radius_m: f64,
        altitude_m: f64,
        speed_mps: f64,
    ) -> Result<Route, RouteError> {
        let c = Vector2::new(
            finite("center_ne_m[0]", center_ne_m[0])?,
            finite("center_ne_m[1]", center_ne_m[1])?,
        );
        let h = along(finite("heading_rad", heading_rad)?);
        let radius = positive("loop_radius_m", loop_radius_m)?;
        let altitude = finite("altitude_m", altitude_m)?;
        let v = positive("speed_mps", speed_mps)?;
        let r = right_of(h);
        let mut b = Builder::new();
        b.arc(c + r * radius, radius, angle_of(-r), TAU, v, None);
        b.arc(c - r * radius, radius, angle_of(r), -TAU, v, None);
        let profile = level_profile(altitude, b.s_m);
        b.finish(profile, true)
    }

    /// The same path flown at airspeed in the steady horizontal wind `wind_ne_mps` (north, east;
    /// m/s): each piece's speed becomes the airspeed it is flown at, and the reference advances
    /// at the ground speed that airspeed and the wind give on its course
    /// ([`ground_speed`]: crabbed into the crosswind, faster downwind, slower upwind). Straights
    /// keep one ground speed; in a turn it changes with the course, so each arc gets a clock of
    /// ticks at least every quarter degree of turn, integrated by Simpson's rule. The path, the altitude
    /// profile and the arc lengths are unchanged; times, speeds and turn rates change.
    ///
    /// Refused if the wind is not slower than every piece's airspeed.
    ///
    /// ```
    /// use shared::route::Route;
    /// // A 300 m circle at 25 m/s of airspeed in 10 m/s of wind from the west.
    /// let calm = Route::racetrack([0.0, 0.0], 0.0, 0.0, 300.0, 100.0, 25.0, true).unwrap();
    /// let windy = calm.clone().at_airspeed([0.0, 10.0]).unwrap();
    /// // Heading north the wind is across: sqrt(25^2 - 10^2) over the ground.
    /// assert!((windy.at_time(0.0).speed_mps - 525f64.sqrt()).abs() < 1e-9);
    /// // Downwind (heading east, a quarter of the way round) it is 25 + 10.
    /// let east = (0..2000)
    ///     .map(|k| windy.at_time(k as f64 * 0.05))
    ///     .find(|p| (p.course_rad - std::f64::consts::FRAC_PI_2).abs() < 0.002)
    ///     .unwrap();
    /// assert!((east.speed_mps - 35.0).abs() < 0.01);
    /// // The lap takes longer than in calm air: the slow upwind side dominates.
    /// assert!(windy.lap_duration_s() > calm.lap_duration_s());
    /// ```
    pub fn at_airspeed(mut self, wind_ne_mps: [f64; 2]) -> Result<Route, RouteError> {
        let w = Vector2::new(
            finite("wind_ne_mps[0]", wind_ne_mps[0])?,
            finite("wind_ne_mps[1]", wind_ne_mps[1])?,
        );
        let wind_mps = w.norm();
        if let Some(p) = self.pieces.iter().find(|p| wind_mps >= p.speed_mps) {
            return Err(RouteError::WindTooStrong {
                wind_mps,
                airspeed_mps: p.speed_mps,
            });
        }
        let Route { pieces, ticks, .. } = &mut self;
        ticks.clear();
        let mut t_s = 0.0;
        for p in pieces.iter_mut() {
            let airspeed = p.speed_mps;
            let shape = p.shape;
            let speed_at = |u_m: f64| ground_speed(w, airspeed, along(eval_shape(&shape, u_m).1));
            p.airspeed_mps = Some(airspeed);
            p.start_t_s = t_s;
            match shape {
                Shape::Line { direction, .. } => {
                    p.speed_mps = ground_speed(w, airspeed, direction);
                    t_s += p.length_m / p.speed_mps;
                }
                Shape::Arc { sweep_rad, .. } => {
                    let n = (sweep_rad.abs() / TICK_RAD).ceil().max(1.0) as usize;
                    let h_m = p.length_m / n as f64;
                    let first = ticks.len();
                    let mut tick = Tick {
                        u_m: 0.0,
                        t_s: 0.0,
                        v_mps: speed_at(0.0),
                    };
                    ticks.push(tick);
                    let mut fastest = tick.v_mps;
                    for k in 1..=n {
                        let u1 = if k == n { p.length_m } else { k as f64 * h_m };
                        let mid = speed_at((tick.u_m + u1) / 2.0);
                        let end = speed_at(u1);
                        let dt = (u1 - tick.u_m) / 6.0 * (1.0 / tick.v_mps + 4.0 / mid + 1.0 / end);
                        tick = Tick {
                            u_m: u1,
                            t_s: tick.t_s + dt,
                            v_mps: end,
                        };
                        ticks.push(tick);
                        fastest = fastest.max(end);
                    }
                    p.ticks = Some((first, ticks.len()));
                    p.speed_mps = fastest;
                    t_s += tick.t_s;
                }
            }
        }
        if !(t_s.is_finite() && t_s > 0.0) {
            return Err(RouteError::Degenerate {
                length_m: self.lap_length_m,
                duration_s: t_s,
            });
        }
        self.lap_duration_s = t_s;
        self.wind_ne_mps = Some(w);
        Ok(self)
    }

    /// The steady wind (north, east; m/s) a route timed at airspeed is timed in; `None` for a
    /// route timed at ground speed.
    pub fn timing_wind_ne_mps(&self) -> Option<Vector2<f64>> {
        self.wind_ne_mps
    }

    /// The slowest and the fastest ground speed along the route (m/s); at airspeed, over the
    /// clocks' ticks (within 1e-4 m/s of the extremes between them).
    pub fn ground_speed_range_mps(&self) -> (f64, f64) {
        let ticked = |p: &Piece| {
            p.ticks
                .and_then(|(first, last)| self.ticks.get(first..last))
                .unwrap_or(&[])
        };
        self.pieces
            .iter()
            .flat_map(|p| {
                let own = std::iter::once(p.speed_mps).filter(|_| p.ticks.is_none());
                own.chain(ticked(p).iter().map(|t| t.v_mps))
            })
            .fold((f64::INFINITY, 0.0), |(lo, hi), v| (lo.min(v), hi.max(v)))
    }

    /// How an aircraft on the reference at its start flies: heading (rad) and airspeed (m/s). At
    /// ground speed that is the course and the speed (the wind is not the route's business); at
    /// airspeed, crabbed into the wind so that the track is the route's course.
    pub fn start_heading_and_airspeed(&self) -> (f64, f64) {
        let start = self.at_time(0.0);
        match self.wind_ne_mps {
            None => (start.course_rad, start.speed_mps),
            Some(w) => {
                let air = along(start.course_rad) * start.speed_mps - w;
                (wrap_pi(angle_of(air)), air.norm())
            }
        }
    }

    /// The reference at time `t_s` (t = 0 is the route's start; a negative or NaN time is taken as
    /// 0). Closed routes wrap around; open routes continue straight and level along the last
    /// leg's direction at its speed after the end.
    pub fn at_time(&self, t_s: f64) -> RoutePoint {
        let t = if t_s > 0.0 { t_s } else { 0.0 };
        let period = self.lap_duration_s;
        if !(period > 0.0 && period.is_finite()) {
            // Not reachable through the constructors (every route has a positive length and
            // speed); kept so that a degenerate route still answers without dividing by zero.
            return self.eval_in_lap(0.0, 0.0);
        }
        if self.closed {
            let laps = (t / period).floor();
            let in_lap = t - laps * period;
            // Rounding can land a hair outside the lap; an infinite time lands on NaN.
            let in_lap = if (0.0..=period).contains(&in_lap) {
                in_lap
            } else {
                0.0
            };
            return self.eval_in_lap(in_lap, laps * self.lap_length_m);
        }
        if t <= period {
            return self.eval_in_lap(t, 0.0);
        }
        let end = self.eval_in_lap(period, 0.0);
        let extra_m = (t - period) * end.speed_mps;
        let dir = along(end.course_rad);
        let ne = end.position_ned_m.xy() + dir * extra_m;
        RoutePoint {
            position_ned_m: Vector3::new(ne.x, ne.y, end.position_ned_m.z),
            velocity_ned_mps: Vector3::new(dir.x * end.speed_mps, dir.y * end.speed_mps, 0.0),
            course_rad: end.course_rad,
            course_rate_rps: 0.0,
            speed_mps: end.speed_mps,
            arc_length_m: self.lap_length_m + extra_m,
        }
    }

    /// The reference `t_s` into one pass, `t_s` in [0, lap duration], plus `s_offset_m` of arc
    /// length from earlier laps.
    fn eval_in_lap(&self, t_s: f64, s_offset_m: f64) -> RoutePoint {
        let idx = self
            .pieces
            .partition_point(|p| p.start_t_s <= t_s)
            .saturating_sub(1);
        let Some(piece) = self.pieces.get(idx) else {
            return RoutePoint {
                position_ned_m: Vector3::zeros(),
                velocity_ned_mps: Vector3::zeros(),
                course_rad: 0.0,
                course_rate_rps: 0.0,
                speed_mps: 0.0,
                arc_length_m: s_offset_m,
            };
        };
        let (u, v) = match piece.ticks {
            None => {
                let v = piece.speed_mps;
                (((t_s - piece.start_t_s) * v).clamp(0.0, piece.length_m), v)
            }
            Some((first, last)) => on_clock(
                self.ticks.get(first..last).unwrap_or(&[]),
                t_s - piece.start_t_s,
                piece.length_m,
            ),
        };
        let (ne, course, curvature) = eval_shape(&piece.shape, u);
        let s = piece.start_s_m + u;
        let (altitude, slope) = self.altitude_at(s);
        let tangent = along(course);
        RoutePoint {
            position_ned_m: Vector3::new(ne.x, ne.y, -altitude),
            velocity_ned_mps: Vector3::new(tangent.x * v, tangent.y * v, -slope * v),
            course_rad: course,
            course_rate_rps: curvature * v,
            speed_mps: v,
            arc_length_m: s_offset_m + s,
        }
    }

    /// Altitude (m) and its slope along the path (m per m of arc length) at arc length `s_m` of a
    /// lap. At a knot the slope is that of the interval that follows.
    fn altitude_at(&self, s_m: f64) -> (f64, f64) {
        let k = &self.profile;
        let Some(last) = k.last() else {
            return (0.0, 0.0);
        };
        let hi = k.partition_point(|knot| knot.s_m <= s_m);
        if hi == 0 {
            return (k[0].altitude_m, 0.0);
        }
        if hi >= k.len() {
            return (last.altitude_m, 0.0);
        }
        let (a, b) = (k[hi - 1], k[hi]);
        let ds = b.s_m - a.s_m;
        if ds.is_nan() || ds <= 0.0 {
            return (b.altitude_m, 0.0);
        }
        let slope = (b.altitude_m - a.altitude_m) / ds;
        (a.altitude_m + slope * (s_m - a.s_m), slope)
    }

    /// Horizontal length of one pass (open route) or one lap (closed route) (m).
    pub fn lap_length_m(&self) -> f64 {
        self.lap_length_m
    }

    /// Time to fly one pass or one lap (s).
    pub fn lap_duration_s(&self) -> f64 {
        self.lap_duration_s
    }

    /// Whether the route is a closed circuit (wraps around) rather than a single pass.
    pub fn is_closed(&self) -> bool {
        self.closed
    }

    /// The largest |vertical rate| along the route (m/s).
    pub fn max_climb_rate_mps(&self) -> f64 {
        self.climbs()
            .into_iter()
            .map(|c| c.rate_mps)
            .fold(0.0, f64::max)
    }

    /// The smallest arc radius (m); `f64::INFINITY` if the route has no arcs.
    pub fn min_turn_radius_m(&self) -> f64 {
        self.turns()
            .map(|t| t.radius_m)
            .fold(f64::INFINITY, f64::min)
    }

    /// The largest centripetal acceleration v^2 / R the route asks for (m/s^2); 0 without arcs.
    pub fn max_lateral_accel_mps2(&self) -> f64 {
        self.turns()
            .map(|t| t.speed_mps * t.speed_mps / t.radius_m)
            .fold(0.0, f64::max)
    }

    /// Every arc of the route.
    pub(crate) fn turns(&self) -> impl Iterator<Item = Turn> + '_ {
        self.pieces.iter().filter_map(|p| match p.shape {
            Shape::Arc {
                radius_m,
                sweep_rad,
                ..
            } => Some(Turn {
                radius_m,
                speed_mps: p.speed_mps,
                clockwise: sweep_rad > 0.0,
                waypoint: p.waypoint,
            }),
            Shape::Line { .. } => None,
        })
    }

    /// The reference at every tick of every arc of a route timed at airspeed (nothing for one
    /// timed at ground speed, whose arcs are flown at one speed): where in which turn, the ground
    /// speed and its rate of change as the turn sweeps the wind, and the course rate.
    pub(crate) fn turn_samples(&self) -> Vec<TurnSample> {
        let Some(w) = self.wind_ne_mps else {
            return Vec::new();
        };
        let mut out = Vec::new();
        for p in &self.pieces {
            let (
                Shape::Arc {
                    radius_m,
                    sweep_rad,
                    ..
                },
                Some((first, last)),
            ) = (p.shape, p.ticks)
            else {
                continue;
            };
            let turn = Turn {
                radius_m,
                speed_mps: p.speed_mps,
                clockwise: sweep_rad > 0.0,
                waypoint: p.waypoint,
            };
            for tick in self.ticks.get(first..last).unwrap_or(&[]) {
                let (_, course_rad, curvature) = eval_shape(&p.shape, tick.u_m);
                let t = along(course_rad);
                let (along_w, cross_w) = (w.dot(&t), w.dot(&right_of(t)));
                let v = tick.v_mps;
                let course_rate_rps = curvature * v;
                // d(ground speed)/d(course) = w.n * V / (V - w.t), from differentiating the
                // wind triangle (dt/dchi = n, dn/dchi = -t).
                let dv_dchi = cross_w * v / (v - along_w);
                out.push(TurnSample {
                    turn,
                    course_rad,
                    speed_mps: v,
                    speed_rate_mps2: dv_dchi * course_rate_rps,
                    course_rate_rps,
                });
            }
        }
        out
    }

    /// The speed of every piece (m/s).
    pub(crate) fn speeds(&self) -> impl Iterator<Item = f64> + '_ {
        self.pieces.iter().map(|p| p.speed_mps)
    }

    /// The vertical rate of each interval between altitude knots: |slope| times the fastest speed
    /// flown over the interval.
    pub(crate) fn climbs(&self) -> Vec<Climb> {
        let lap = self.lap_length_m;
        self.profile
            .windows(2)
            .filter_map(|w| {
                let (a, b) = (w[0], w[1]);
                let ds = b.s_m - a.s_m;
                if ds.is_nan() || ds <= 0.0 {
                    return None;
                }
                let slope = ((b.altitude_m - a.altitude_m) / ds).abs();
                // On closed routes the first and last intervals reach past the lap; test the
                // pieces one lap either side too.
                let overlaps = |p: &Piece| {
                    [-lap, 0.0, lap].iter().any(|shift| {
                        let (lo, hi) = (p.start_s_m + shift, p.start_s_m + p.length_m + shift);
                        lo < b.s_m && hi > a.s_m
                    })
                };
                let speed = self
                    .pieces
                    .iter()
                    .filter(|p| overlaps(p))
                    .map(|p| p.speed_mps)
                    .fold(0.0, f64::max);
                Some(Climb {
                    to_waypoint: b.waypoint,
                    rate_mps: slope * speed,
                })
            })
            .collect()
    }
}

fn level_profile(altitude_m: f64, lap_m: f64) -> Vec<Knot> {
    vec![
        Knot {
            s_m: 0.0,
            altitude_m,
            waypoint: None,
        },
        Knot {
            s_m: lap_m,
            altitude_m,
            waypoint: None,
        },
    ]
}

/// An arc of a route, as the scenario checks see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Turn {
    pub radius_m: f64,
    pub speed_mps: f64,
    /// A right turn.
    pub clockwise: bool,
    /// The waypoint whose fillet it is, for waypoint routes.
    pub waypoint: Option<usize>,
}

/// The reference at one point of a turn flown at airspeed, as the scenario checks see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TurnSample {
    /// The turn; its speed the fastest over it.
    pub turn: Turn,
    /// Course over ground (rad).
    pub course_rad: f64,
    /// Ground speed (m/s).
    pub speed_mps: f64,
    /// Its rate of change (m/s^2).
    pub speed_rate_mps2: f64,
    /// Course rate, positive right (rad/s).
    pub course_rate_rps: f64,
}

/// The vertical rate between two altitude knots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Climb {
    /// The waypoint at the end of the interval, for waypoint routes.
    pub to_waypoint: Option<usize>,
    /// |vertical rate| (m/s).
    pub rate_mps: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wp(north_m: f64, east_m: f64, altitude_m: f64, airspeed_mps: f64) -> Waypoint {
        Waypoint {
            north_m,
            east_m,
            altitude_m,
            airspeed_mps,
        }
    }

    fn angle_diff(a: f64, b: f64) -> f64 {
        wrap_pi(a - b).abs()
    }

    /// Continuity of position and course at every joint, checked both on the pieces themselves
    /// and through `at_time` just either side of each joint.
    fn assert_continuous(route: &Route) {
        let pieces = &route.pieces;
        let mut pairs: Vec<(usize, usize)> = (1..pieces.len()).map(|i| (i - 1, i)).collect();
        if route.closed {
            pairs.push((pieces.len() - 1, 0));
        }
        for (a, b) in pairs {
            let (pa, ca, _) = eval_shape(&pieces[a].shape, pieces[a].length_m);
            let (pb, cb, _) = eval_shape(&pieces[b].shape, 0.0);
            assert!(
                (pa - pb).norm() < 1e-6,
                "position jumps between pieces {a} and {b}"
            );
            assert!(
                angle_diff(ca, cb) < 1e-9,
                "course jumps between pieces {a} and {b}"
            );
        }
        for p in pieces.iter().skip(1) {
            let before = route.at_time(p.start_t_s - 1e-6);
            let after = route.at_time(p.start_t_s + 1e-6);
            assert!((before.position_ned_m - after.position_ned_m).norm() < 1e-3);
            assert!(angle_diff(before.course_rad, after.course_rad) < 1e-5);
            assert!((after.arc_length_m - before.arc_length_m).abs() < 1e-3);
        }
        let (first, last) = (&pieces[0], &pieces[pieces.len() - 1]);
        assert_eq!(first.start_s_m, 0.0);
        assert_eq!(first.start_t_s, 0.0);
        assert!((last.start_s_m + last.length_m - route.lap_length_m).abs() < 1e-6);
    }

    /// Velocity, course, course rate and arc length agree with finite differences of the
    /// position, course and path, sampled through one lap and a little beyond.
    fn assert_consistent_derivatives(route: &Route) {
        let dt = 1e-3;
        let steps = ((route.lap_duration_s * 1.1) / dt) as usize;
        let mut path_m = 0.0;
        let mut prev = route.at_time(0.0);
        let joints: Vec<f64> = route.pieces.iter().map(|p| p.start_t_s).collect();
        let near_joint = |t: f64| {
            joints
                .iter()
                .chain([route.lap_duration_s].iter())
                .any(|j| (t - j).abs() < 2.0 * dt)
        };
        for k in 1..=steps {
            let t = k as f64 * dt;
            let here = route.at_time(t);
            path_m += (here.position_ned_m.xy() - prev.position_ned_m.xy()).norm();
            if !near_joint(t) && k % 97 == 0 {
                let a = route.at_time(t - dt / 2.0);
                let b = route.at_time(t + dt / 2.0);
                let v = (b.position_ned_m - a.position_ned_m) / dt;
                assert!(
                    (v - here.velocity_ned_mps).norm() < 1e-3,
                    "t {t}: velocity {} vs finite difference {v}",
                    here.velocity_ned_mps
                );
                let h = here.velocity_ned_mps.xy();
                assert!(angle_diff(h.y.atan2(h.x), here.course_rad) < 1e-9);
                assert!((h.norm() - here.speed_mps).abs() < 1e-9);
                let rate = wrap_pi(b.course_rad - a.course_rad) / dt;
                assert!(
                    (rate - here.course_rate_rps).abs() < 1e-6,
                    "t {t}: course rate"
                );
            }
            prev = here;
        }
        let end = route.at_time(steps as f64 * dt);
        assert!(
            (end.arc_length_m - path_m).abs() < 1e-6 * path_m.max(1.0),
            "arc length {} vs path {path_m}",
            end.arc_length_m
        );
    }

    fn assert_closes(route: &Route) {
        let t = route.lap_duration_s;
        let (a, b) = (route.at_time(0.0), route.at_time(t));
        assert!((a.position_ned_m - b.position_ned_m).norm() < 1e-6);
        assert!(angle_diff(a.course_rad, b.course_rad) < 1e-9);
        assert!((b.arc_length_m - route.lap_length_m).abs() < 1e-6);
        // The second lap repeats the first, with the arc length one lap further on.
        for x in [3.0, 17.5, t / 2.0] {
            let (p, q) = (route.at_time(x), route.at_time(x + 2.0 * t));
            assert!((p.position_ned_m - q.position_ned_m).norm() < 1e-6);
            assert!((q.arc_length_m - p.arc_length_m - 2.0 * route.lap_length_m).abs() < 1e-6);
        }
    }

    #[test]
    fn closed_square_has_the_expected_lap_closes_and_turns_right() {
        let (a, r) = (1000.0, 200.0);
        // North, east, south, west: clockwise seen from above, so every fillet turns right.
        let w = [
            wp(0.0, 0.0, 100.0, 25.0),
            wp(a, 0.0, 100.0, 25.0),
            wp(a, a, 100.0, 25.0),
            wp(0.0, a, 100.0, 25.0),
        ];
        let route = Route::from_waypoints(&w, r, true).unwrap();
        let lap = 4.0 * (a - 2.0 * r) + TAU * r;
        assert!((route.lap_length_m() - lap).abs() < 1e-9);
        assert!((route.lap_duration_s() - lap / 25.0).abs() < 1e-9);
        assert!(route.is_closed());
        assert_eq!(route.min_turn_radius_m(), r);
        assert_eq!(route.max_climb_rate_mps(), 0.0);
        assert_continuous(&route);
        assert_consistent_derivatives(&route);
        assert_closes(&route);
        // It starts where the fillet at waypoint 0 ends, heading for waypoint 1.
        let start = route.at_time(0.0);
        assert!((start.position_ned_m - Vector3::new(r, 0.0, -100.0)).norm() < 1e-9);
        assert!(start.course_rad.abs() < 1e-12);
        for p in &route.pieces {
            let mid = route.at_time(p.start_t_s + p.length_m / p.speed_mps / 2.0);
            match p.shape {
                Shape::Arc { .. } => assert!((mid.course_rate_rps - 25.0 / r).abs() < 1e-12),
                Shape::Line { .. } => assert_eq!(mid.course_rate_rps, 0.0),
            }
        }
    }

    #[test]
    fn fillets_turn_the_way_the_geometry_needs_and_pass_inside_the_waypoint() {
        let r = 300.0;
        // North, then right to north-east-ish, then left back to north.
        let w = [
            wp(0.0, 0.0, 100.0, 25.0),
            wp(1000.0, 0.0, 100.0, 25.0),
            wp(1800.0, 600.0, 100.0, 25.0),
            wp(2800.0, 600.0, 100.0, 25.0),
        ];
        let route = Route::from_waypoints(&w, r, false).unwrap();
        assert_continuous(&route);
        assert_consistent_derivatives(&route);
        let arcs: Vec<&Piece> = route
            .pieces
            .iter()
            .filter(|p| matches!(p.shape, Shape::Arc { .. }))
            .collect();
        assert_eq!(arcs.len(), 2);
        let turn = (600.0f64).atan2(800.0);
        for (arc, (waypoint, sign)) in arcs.iter().zip([(1usize, 1.0), (2, -1.0)]) {
            assert_eq!(arc.waypoint, Some(waypoint));
            let mid_t = arc.start_t_s + arc.length_m / arc.speed_mps / 2.0;
            let mid = route.at_time(mid_t);
            assert!((mid.course_rate_rps - sign * 25.0 / r).abs() < 1e-12);
            // Closest approach: the fillet midpoint, R (sec(turn/2) - 1) inside the corner.
            let corner = Vector2::new(w[waypoint].north_m, w[waypoint].east_m);
            let miss = (mid.position_ned_m.xy() - corner).norm();
            assert!((miss - r * (1.0 / (turn / 2.0).cos() - 1.0)).abs() < 1e-6);
            assert!((arc.length_m - r * turn).abs() < 1e-9);
        }
        let straight = |k: usize| {
            Vector2::new(
                w[k + 1].north_m - w[k].north_m,
                w[k + 1].east_m - w[k].east_m,
            )
            .norm()
        };
        let tangent = r * (turn / 2.0).tan();
        let lap = straight(0) + straight(1) + straight(2) - 4.0 * tangent + 2.0 * r * turn;
        assert!((route.lap_length_m() - lap).abs() < 1e-6);
        assert!(
            (route.at_time(0.0).position_ned_m - Vector3::new(0.0, 0.0, -100.0)).norm() < 1e-12
        );
        let end = route.at_time(route.lap_duration_s());
        assert!((end.position_ned_m - Vector3::new(2800.0, 600.0, -100.0)).norm() < 1e-6);
    }

    #[test]
    fn altitude_is_linear_between_closest_approaches_and_the_climb_rate_is_reported() {
        let r = 250.0;
        let w = [
            wp(0.0, 0.0, 100.0, 25.0),
            wp(1500.0, 0.0, 140.0, 25.0),
            wp(1500.0, 1500.0, 140.0, 20.0),
            wp(0.0, 1500.0, 100.0, 30.0),
        ];
        let route = Route::from_waypoints(&w, r, false).unwrap();
        assert_continuous(&route);
        assert_consistent_derivatives(&route);
        // Knots at the ends and the fillet midpoints carry the waypoint altitudes.
        let knot_s: Vec<f64> = route.profile.iter().map(|k| k.s_m).collect();
        for (k, s) in knot_s.iter().enumerate() {
            assert_eq!(route.altitude_at(*s).0, w[k].altitude_m);
        }
        let quarter = r * FRAC_PI_2 / 2.0;
        assert!((knot_s[1] - (1500.0 - r + quarter)).abs() < 1e-9);
        // Leg 0 -> 1 climbs 40 m over the arc length to the knot at 25 m/s; leg 2 -> 3 descends
        // 40 m over the next interval, flown at 20 m/s (the fillet at waypoint 2) and 30 m/s.
        let climb = 40.0 / knot_s[1] * 25.0;
        let descent = 40.0 / (knot_s[3] - knot_s[2]) * 30.0;
        assert!((route.max_climb_rate_mps() - climb.max(descent)).abs() < 1e-12);
        let early = route.at_time(10.0);
        assert!(
            (early.velocity_ned_mps.z + climb).abs() < 1e-12,
            "climbing means down < 0"
        );
        let mut sampled = 0.0f64;
        let mut t = 0.0;
        while t < route.lap_duration_s() {
            sampled = sampled.max(route.at_time(t).velocity_ned_mps.z.abs());
            t += 0.05;
        }
        assert!((sampled - route.max_climb_rate_mps()).abs() < 1e-9);
    }

    #[test]
    fn each_leg_and_its_end_fillet_fly_at_the_speed_of_the_waypoint_they_reach() {
        let w = [
            wp(0.0, 0.0, 100.0, 33.0),
            wp(1000.0, 0.0, 100.0, 20.0),
            wp(1000.0, 1000.0, 100.0, 30.0),
        ];
        let route = Route::from_waypoints(&w, 200.0, false).unwrap();
        let speeds: Vec<(bool, f64)> = route
            .pieces
            .iter()
            .map(|p| (matches!(p.shape, Shape::Arc { .. }), p.speed_mps))
            .collect();
        assert_eq!(speeds, vec![(false, 20.0), (true, 20.0), (false, 30.0)]);
        assert_eq!(route.at_time(0.0).speed_mps, 20.0);
        let t_leg1 = (1000.0 - 200.0) / 20.0;
        assert!((route.at_time(t_leg1 - 1e-3).position_ned_m.x - (800.0 - 0.02)).abs() < 1e-9);
        assert!((route.max_lateral_accel_mps2() - 400.0 / 200.0).abs() < 1e-12);
    }

    #[test]
    fn open_route_continues_straight_and_level_after_its_end() {
        let w = [wp(0.0, 0.0, 100.0, 25.0), wp(0.0, 1000.0, 120.0, 22.0)];
        let route = Route::from_waypoints(&w, 200.0, false).unwrap();
        let t_end = route.lap_duration_s();
        assert!((t_end - 1000.0 / 22.0).abs() < 1e-12);
        let before = route.at_time(t_end - 1.0);
        assert!(before.velocity_ned_mps.z < 0.0);
        let after = route.at_time(t_end + 10.0);
        assert!((after.position_ned_m - Vector3::new(0.0, 1220.0, -120.0)).norm() < 1e-9);
        assert!((after.velocity_ned_mps - Vector3::new(0.0, 22.0, 0.0)).norm() < 1e-12);
        assert!((after.course_rad - FRAC_PI_2).abs() < 1e-12);
        assert_eq!(after.course_rate_rps, 0.0);
        assert!((after.arc_length_m - 1220.0).abs() < 1e-9);
    }

    #[test]
    fn closed_waypoint_route_with_mixed_turns_climbs_closes_and_wraps_its_profile() {
        // An L-shaped circuit: five right turns and one left.
        let w = [
            wp(0.0, 0.0, 100.0, 25.0),
            wp(2000.0, 0.0, 100.0, 25.0),
            wp(2000.0, 2000.0, 130.0, 25.0),
            wp(1200.0, 2000.0, 130.0, 24.0),
            wp(1200.0, 1000.0, 110.0, 26.0),
            wp(0.0, 1000.0, 100.0, 25.0),
        ];
        let route = Route::from_waypoints(&w, 300.0, true).unwrap();
        assert_continuous(&route);
        assert_consistent_derivatives(&route);
        assert_closes(&route);
        let signs: Vec<f64> = route
            .pieces
            .iter()
            .filter_map(|p| match p.shape {
                Shape::Arc { sweep_rad, .. } => Some(sweep_rad.signum()),
                Shape::Line { .. } => None,
            })
            .collect();
        assert_eq!(signs, vec![1.0, 1.0, 1.0, -1.0, 1.0, 1.0]);
        // The profile wraps: the altitude is continuous across the start.
        let a = route
            .at_time(route.lap_duration_s() - 1e-6)
            .position_ned_m
            .z;
        let b = route.at_time(0.0).position_ned_m.z;
        assert!((a - b).abs() < 1e-6);
        assert!(route.max_climb_rate_mps() > 0.0);
    }

    #[test]
    fn racetrack_has_two_straights_and_two_semicircles_either_way_round() {
        let (s, r) = (800.0, 300.0);
        let c = Vector2::new(100.0, -50.0);
        let psi = 0.3;
        for clockwise in [true, false] {
            let route = Route::racetrack([c.x, c.y], psi, s, r, 120.0, 25.0, clockwise).unwrap();
            assert!((route.lap_length_m() - (2.0 * s + TAU * r)).abs() < 1e-9);
            assert_continuous(&route);
            assert_consistent_derivatives(&route);
            assert_closes(&route);
            let start = route.at_time(0.0);
            assert!(angle_diff(start.course_rad, psi) < 1e-12);
            let first_turn = route.at_time(s / 25.0 + 1.0);
            let sign = if clockwise { 1.0 } else { -1.0 };
            assert!((first_turn.course_rate_rps - sign * 25.0 / r).abs() < 1e-12);
            // Every point is a turn radius from the centre line or from a semicircle's centre.
            let h = along(psi);
            let mut t = 0.0;
            while t < route.lap_duration_s() {
                let p = route.at_time(t);
                assert_eq!(p.position_ned_m.z, -120.0);
                let d = p.position_ned_m.xy() - c;
                let x = d.dot(&h);
                let dist = if x.abs() <= s / 2.0 {
                    d.dot(&right_of(h)).abs()
                } else {
                    (d - h * (x.signum() * s / 2.0)).norm()
                };
                assert!((dist - r).abs() < 1e-6, "t {t}: {dist}");
                t += 0.37;
            }
        }
        let circle = Route::racetrack([0.0, 0.0], 0.0, 0.0, 200.0, 100.0, 25.0, true).unwrap();
        assert!((circle.lap_length_m() - TAU * 200.0).abs() < 1e-9);
        assert_continuous(&circle);
    }

    #[test]
    fn figure_eight_crosses_its_centre_on_the_heading_with_opposite_loops() {
        let r = 300.0;
        let psi = -1.0;
        let route = Route::figure_eight([500.0, 200.0], psi, r, 100.0, 25.0).unwrap();
        assert!((route.lap_length_m() - 2.0 * TAU * r).abs() < 1e-9);
        assert_continuous(&route);
        assert_consistent_derivatives(&route);
        assert_closes(&route);
        let half = route.lap_duration_s() / 2.0;
        for t in [0.0, half, 2.0 * half] {
            let p = route.at_time(t);
            assert!((p.position_ned_m.xy() - Vector2::new(500.0, 200.0)).norm() < 1e-6);
            assert!(angle_diff(p.course_rad, psi) < 1e-9);
        }
        assert!(route.at_time(half / 2.0).course_rate_rps > 0.0);
        assert!(route.at_time(1.5 * half).course_rate_rps < 0.0);
        assert_eq!(route.min_turn_radius_m(), r);
    }

    #[test]
    fn a_straight_route_has_no_turns() {
        let w = [
            wp(0.0, 0.0, 100.0, 25.0),
            wp(500.0, 0.0, 100.0, 25.0),
            wp(1000.0, 0.0, 100.0, 25.0),
        ];
        let route = Route::from_waypoints(&w, 200.0, false).unwrap();
        assert_eq!(route.min_turn_radius_m(), f64::INFINITY);
        assert_eq!(route.max_lateral_accel_mps2(), 0.0);
        assert_eq!(route.pieces.len(), 2);
        assert_eq!(route.profile.len(), 3);
        assert_continuous(&route);
    }

    #[test]
    fn bad_routes_are_refused_with_the_reason() {
        let ok = wp(0.0, 0.0, 100.0, 25.0);
        assert_eq!(
            Route::from_waypoints(&[ok], 200.0, false),
            Err(RouteError::TooFewWaypoints {
                kind: "open",
                needed: 2,
                got: 1
            })
        );
        let two = [ok, wp(1000.0, 0.0, 100.0, 25.0)];
        assert!(matches!(
            Route::from_waypoints(&two, 200.0, true),
            Err(RouteError::TooFewWaypoints { needed: 3, .. })
        ));
        let same = [ok, wp(0.0, 0.0, 150.0, 25.0), wp(1000.0, 0.0, 100.0, 25.0)];
        let err = Route::from_waypoints(&same, 200.0, false).unwrap_err();
        assert_eq!(
            err,
            RouteError::CoincidentWaypoints {
                first: 0,
                second: 1
            }
        );
        assert_eq!(err.waypoint(), Some(1));
        let back = [
            ok,
            wp(1000.0, 0.0, 100.0, 25.0),
            wp(500.0, 0.0, 100.0, 25.0),
        ];
        assert_eq!(
            Route::from_waypoints(&back, 200.0, false),
            Err(RouteError::Reversal { waypoint: 1 })
        );
        // A 90-degree fillet of 300 m takes 300 m from each leg; two of them on a 500 m leg overlap.
        let short = [
            ok,
            wp(1000.0, 0.0, 100.0, 25.0),
            wp(1000.0, 500.0, 100.0, 25.0),
            wp(0.0, 500.0, 100.0, 25.0),
        ];
        match Route::from_waypoints(&short, 300.0, false) {
            Err(RouteError::LegTooShort {
                from: 1,
                to: 2,
                needed_m,
                available_m,
            }) => {
                assert!((needed_m - 600.0).abs() < 1e-9);
                assert!((available_m - 500.0).abs() < 1e-9);
            }
            other => panic!("{other:?}"),
        }
        assert!(
            Route::from_waypoints(&short, 250.0, false).is_ok(),
            "exactly tangent fillets"
        );
        for r in [0.0, -5.0, f64::NAN] {
            assert!(Route::from_waypoints(&two, r, false).is_err());
        }
        let nan = [ok, wp(1000.0, f64::NAN, 100.0, 25.0)];
        assert_eq!(
            Route::from_waypoints(&nan, 200.0, false),
            Err(RouteError::NotFinite {
                field: "waypoints[1].east_m".into()
            })
        );
        let slow = [ok, wp(1000.0, 0.0, 100.0, 0.0)];
        assert!(matches!(
            Route::from_waypoints(&slow, 200.0, false),
            Err(RouteError::NotPositive { .. })
        ));
        let crawl = [ok, wp(1000.0, 0.0, 100.0, 1e-320)];
        assert!(matches!(
            Route::from_waypoints(&crawl, 200.0, false),
            Err(RouteError::Degenerate { .. })
        ));
        assert!(matches!(
            Route::racetrack([0.0, 0.0], 0.0, -1.0, 200.0, 100.0, 25.0, true),
            Err(RouteError::Negative { .. })
        ));
        assert!(
            Route::racetrack([0.0, 0.0], f64::INFINITY, 1.0, 200.0, 100.0, 25.0, true).is_err()
        );
        assert!(Route::figure_eight([0.0, 0.0], 0.0, 0.0, 100.0, 25.0).is_err());
        assert!(Route::figure_eight([0.0, 0.0], 0.0, 1e308, 100.0, 25.0).is_err());
    }

    #[test]
    fn odd_times_give_an_answer_without_panicking() {
        let open = Route::from_waypoints(
            &[wp(0.0, 0.0, 100.0, 25.0), wp(1000.0, 0.0, 100.0, 25.0)],
            200.0,
            false,
        )
        .unwrap();
        let closed = Route::figure_eight([0.0, 0.0], 0.0, 300.0, 100.0, 25.0).unwrap();
        for route in [&open, &closed] {
            let start = route.at_time(0.0);
            assert_eq!(route.at_time(-3.0), start);
            assert_eq!(route.at_time(f64::NAN), start);
            let far = route.at_time(1e12);
            assert!(far.position_ned_m.iter().all(|v| v.is_finite()));
            let _ = route.at_time(f64::INFINITY);
        }
    }

    /// The wind triangle closes at every instant: the reference's ground velocity minus the
    /// wind has the route's airspeed.
    fn assert_flies_at_airspeed(route: &Route, airspeed_mps: f64, w: Vector2<f64>) {
        let steps = 4000;
        for k in 0..=steps {
            let t = route.lap_duration_s * 1.05 * k as f64 / steps as f64;
            let p = route.at_time(t);
            let air = p.velocity_ned_mps.xy() - w;
            assert!(
                (air.norm() - airspeed_mps).abs() < 1e-6,
                "t {t}: airspeed {} (ground {})",
                air.norm(),
                p.speed_mps
            );
        }
    }

    #[test]
    fn at_airspeed_the_reference_holds_the_airspeed_and_lets_the_wind_set_the_ground_speed() {
        let w = Vector2::new(-3.0, 12.0);
        let track = Route::racetrack([0.0, 0.0], 0.3, 800.0, 400.0, 120.0, 25.0, true).unwrap();
        let windy = track.clone().at_airspeed([w.x, w.y]).unwrap();
        assert_eq!(windy.timing_wind_ne_mps(), Some(w));
        assert_eq!(windy.lap_length_m(), track.lap_length_m());
        assert_flies_at_airspeed(&windy, 25.0, w);
        assert_continuous(&windy);
        assert_consistent_derivatives(&windy);
        assert_closes(&windy);
        // The lap takes what the integral of ds / V_g over the path says, from an independent
        // fine sum over arc length.
        let n = 200_000;
        let ds = track.lap_length_m() / n as f64;
        let mut expected_s = 0.0;
        let mut t = 0.0;
        for _ in 0..n {
            // The calm route's time maps to arc length linearly (one speed): find the course at
            // the middle of each slice.
            let mid = track.at_time((t + 0.5) * ds / 25.0).course_rad;
            expected_s += ds / ground_speed(w, 25.0, along(mid));
            t += 1.0;
        }
        assert!(
            (windy.lap_duration_s() - expected_s).abs() < 1e-6 * expected_s,
            "{} vs {expected_s}",
            windy.lap_duration_s()
        );
        // Slowest straight into the wind's along-track part, fastest with it.
        let speeds: Vec<f64> = (0..2000)
            .map(|k| {
                windy
                    .at_time(k as f64 * windy.lap_duration_s() / 2000.0)
                    .speed_mps
            })
            .collect();
        let (lo, hi) = speeds.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
        assert!((lo - (25.0 - w.norm())).abs() < 0.05, "slowest {lo}");
        assert!((hi - (25.0 + w.norm())).abs() < 0.05, "fastest {hi}");
        let (slowest, fastest) = windy.ground_speed_range_mps();
        // Over the ticks, a quarter degree apart: the extremes between them are within 1e-4.
        assert!(
            slowest <= lo + 1e-4 && (slowest - (25.0 - w.norm())).abs() < 1e-3,
            "{slowest} {lo}"
        );
        assert!(fastest >= hi - 1e-4 && (fastest - (25.0 + w.norm())).abs() < 1e-3);
        // The start: crabbed into the wind at the airspeed, tracking the route's course.
        let (heading, airspeed) = windy.start_heading_and_airspeed();
        assert!((airspeed - 25.0).abs() < 1e-9);
        let ground = along(heading) * airspeed + w;
        assert!(angle_diff(angle_of(ground), windy.at_time(0.0).course_rad) < 1e-9);
        // The turns' samples agree with the reference between them.
        let samples = windy.turn_samples();
        assert!(samples.len() >= 2 * 720);
        for s in &samples {
            assert!((s.speed_mps - ground_speed(w, 25.0, along(s.course_rad))).abs() < 1e-9);
            // The speed's rate, against a finite difference of the wind triangle over course.
            let h = 1e-6;
            let dv = (ground_speed(w, 25.0, along(s.course_rad + h))
                - ground_speed(w, 25.0, along(s.course_rad - h)))
                / (2.0 * h);
            assert!((s.speed_rate_mps2 - dv * s.course_rate_rps).abs() < 1e-6);
        }
    }

    #[test]
    fn at_airspeed_in_calm_air_is_the_ground_speed_timing_and_waypoint_routes_keep_their_speeds() {
        let waypoints = [
            wp(0.0, 0.0, 100.0, 25.0),
            wp(1400.0, 0.0, 100.0, 22.0),
            wp(1400.0, 1400.0, 140.0, 28.0),
            wp(2800.0, 1400.0, 140.0, 25.0),
        ];
        let ground = Route::from_waypoints(&waypoints, 300.0, false).unwrap();
        let calm = ground.clone().at_airspeed([0.0, 0.0]).unwrap();
        assert!((calm.lap_duration_s() - ground.lap_duration_s()).abs() < 1e-9);
        for k in 0..500 {
            let t = k as f64 * 0.7;
            let (a, b) = (ground.at_time(t), calm.at_time(t));
            assert!((a.position_ned_m - b.position_ned_m).norm() < 1e-6, "t {t}");
            assert!(
                (a.velocity_ned_mps - b.velocity_ned_mps).norm() < 1e-9,
                "t {t}"
            );
        }
        // In wind, each leg and fillet holds its own waypoint's airspeed.
        let w = Vector2::new(6.0, -4.0);
        let windy = ground.at_airspeed([w.x, w.y]).unwrap();
        for p in &windy.pieces {
            let va = p.airspeed_mps.unwrap();
            let mid = windy.at_time(p.start_t_s + 0.5);
            assert!(((mid.velocity_ned_mps.xy() - w).norm() - va).abs() < 1e-6);
        }
        assert_continuous(&windy);
        assert_consistent_derivatives(&windy);
    }

    #[test]
    fn a_wind_as_fast_as_the_airspeed_is_refused() {
        let eight = Route::figure_eight([0.0, 0.0], 0.0, 300.0, 100.0, 20.0).unwrap();
        assert!(matches!(
            eight.clone().at_airspeed([0.0, 20.0]),
            Err(RouteError::WindTooStrong { .. })
        ));
        assert!(matches!(
            eight.clone().at_airspeed([f64::NAN, 0.0]),
            Err(RouteError::NotFinite { .. })
        ));
        let e = eight.at_airspeed([16.0, 12.0]).unwrap_err();
        assert!(e.to_string().contains("20.0 m/s is not slower"), "{e}");
    }
}
