//! The map figure's layout, pure: which moments get an enlarged panel (the closest approach
//! between aircraft, and each obstacle pass, the passes of obstacles side by side taken
//! together), and where labels go so that no two overlap. `plots` draws what this decides.

use crate::metrics::{Encounter, Encounters};
use shared::scenario::Scenario;

/// Enlarged panels at most: the closest approach and the three closest obstacle passes.
pub const MAX_ZOOMS: usize = 4;

/// An enlarged panel of the map.
#[derive(Debug, Clone, PartialEq)]
pub struct Zoom {
    /// Its title, a line for each thing it shows: what happened, who, how close, when.
    pub lines: Vec<String>,
    /// The moment (s).
    pub time_s: f64,
    /// Where (east, north; m): the panel's centre.
    pub center_en_m: (f64, f64),
    /// Half the panel's width and height (m).
    pub half_m: f64,
    /// The closest approach's pair of aircraft, for a panel of one.
    pub pair: Option<(usize, usize)>,
    /// The obstacles passed, for a panel of a pass.
    pub obstacles: Vec<usize>,
    /// How close (m): between the pair, or clear of the nearest obstacle's surface.
    pub distance_m: f64,
    /// The closest pass of the panel's obstacles: aircraft, clearance (m), when (s).
    pub pass: Option<(usize, f64, f64)>,
}

impl Zoom {
    /// Its title on one line.
    pub fn title(&self) -> String {
        self.lines.join("; ")
    }

    /// Whether (east, north) is inside the panel.
    pub fn contains(&self, (east, north): (f64, f64)) -> bool {
        (east - self.center_en_m.0).abs() <= self.half_m
            && (north - self.center_en_m.1).abs() <= self.half_m
    }
}

/// The panels a run's map enlarges: its closest approach between two aircraft, then the
/// obstacle passes from the closest, a pass within a panel already chosen (in place and within
/// 10 s) taken into it; [`MAX_ZOOMS`] at most.
pub fn zooms(scenario: &Scenario, encounters: &Encounters) -> Vec<Zoom> {
    let mut out = Vec::new();
    if let Some(c) = encounters.closest {
        out.push(Zoom {
            lines: vec![format!(
                "closest: aircraft {} and {}, {:.1} m apart at {:.1} s",
                c.aircraft, c.other, c.distance_m, c.time_s
            )],
            time_s: c.time_s,
            center_en_m: c.east_north_m,
            half_m: (2.5 * c.distance_m).max(40.0),
            pair: Some((c.aircraft, c.other)),
            obstacles: Vec::new(),
            distance_m: c.distance_m,
            pass: None,
        });
    }
    let mut passes: Vec<Encounter> = encounters.passes.iter().flatten().copied().collect();
    passes.sort_by(|a, b| a.distance_m.total_cmp(&b.distance_m));
    let margin = scenario.mpc.obstacle_margin_m;
    for p in passes {
        let o = &scenario.obstacles[p.other];
        if let Some(z) = out
            .iter_mut()
            .find(|z| z.contains(p.east_north_m) && (z.time_s - p.time_s).abs() <= 10.0)
        {
            // The first pass taken into a panel is its closest.
            if z.obstacles.is_empty() && z.pair.is_some() {
                z.pass = Some((p.aircraft, p.distance_m, p.time_s));
            }
            z.obstacles.push(p.other);
            continue;
        }
        if out.len() == MAX_ZOOMS {
            continue;
        }
        out.push(Zoom {
            lines: Vec::new(),
            time_s: p.time_s,
            center_en_m: p.east_north_m,
            half_m: (1.5 * (o.radius_m + margin) + p.distance_m).max(60.0),
            pair: None,
            obstacles: vec![p.other],
            distance_m: p.distance_m,
            pass: Some((p.aircraft, p.distance_m, p.time_s)),
        });
    }
    for z in &mut out {
        z.obstacles.sort_unstable();
        let pass = z.pass.map(|(aircraft, clear_m, t)| {
            let noun = if z.obstacles.len() == 1 {
                "obstacle"
            } else {
                "obstacles"
            };
            format!(
                "{noun} {}: aircraft {aircraft} {clear_m:.1} m clear at {t:.1} s",
                ranges(&z.obstacles)
            )
        });
        z.lines.extend(pass);
    }
    out
}

/// `0, 1, 2, 5` as `0-2, 5`.
fn ranges(sorted: &[usize]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut k = 0;
    while k < sorted.len() {
        let mut j = k;
        while j + 1 < sorted.len() && sorted[j + 1] == sorted[j] + 1 {
            j += 1;
        }
        parts.push(if j > k + 1 {
            format!("{}-{}", sorted[k], sorted[j])
        } else if j == k + 1 {
            format!("{}, {}", sorted[k], sorted[j])
        } else {
            sorted[k].to_string()
        });
        k = j + 1;
    }
    parts.join(", ")
}

/// What the map figure drew: every label's box (in the figure's pixels) and its enlarged
/// panels.
#[derive(Debug, Clone, PartialEq)]
pub struct MapLayout {
    /// Every label drawn on the map and its panels.
    pub labels: Vec<LabelBox>,
    /// The enlarged panels, in the order they are drawn (A, B, ...).
    pub zooms: Vec<Zoom>,
}

/// A label's box on the figure, in pixels (x right, y down), half-open.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LabelBox {
    /// Its text.
    pub text: String,
    /// Left.
    pub x0: i32,
    /// Top.
    pub y0: i32,
    /// Right.
    pub x1: i32,
    /// Bottom.
    pub y1: i32,
}

impl LabelBox {
    /// Whether the two boxes share a pixel.
    pub fn intersects(&self, other: &LabelBox) -> bool {
        self.x0 < other.x1 && other.x0 < self.x1 && self.y0 < other.y1 && other.y0 < self.y1
    }
}

/// Where a label goes first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Right of its anchor.
    Right,
    /// Above it (then below).
    Above,
}

/// Places labels where none overlaps another: each beside its anchor, at the first of a ring
/// of positions (right, left, above, below, the corners; then a label further out, and two)
/// that is inside the bounds and clear of every label placed before.
#[derive(Debug, Clone)]
pub struct Placer {
    bounds: (i32, i32, i32, i32),
    /// Boxes kept clear that are not labels.
    reserved: Vec<LabelBox>,
    placed: Vec<LabelBox>,
}

impl Placer {
    /// Labels inside (x0, y0, x1, y1).
    pub fn new(bounds: (i32, i32, i32, i32)) -> Self {
        Self {
            bounds,
            reserved: Vec::new(),
            placed: Vec::new(),
        }
    }

    /// Keeps a box clear that is not a label (a legend, a title).
    pub fn reserve(&mut self, b: LabelBox) {
        self.reserved.push(b);
    }

    /// Where `text` of `(w, h)` pixels goes near `anchor`: its top-left corner, or `None`
    /// where every position is taken.
    pub fn place(
        &mut self,
        text: &str,
        anchor: (i32, i32),
        size: (i32, i32),
    ) -> Option<(i32, i32)> {
        self.place_preferring(text, anchor, size, Side::Right)
    }

    /// [`Placer::place`], trying `first` before the others.
    pub fn place_preferring(
        &mut self,
        text: &str,
        anchor: (i32, i32),
        (w, h): (i32, i32),
        first: Side,
    ) -> Option<(i32, i32)> {
        let gap = 8;
        let (ax, ay) = anchor;
        for ring in 0..3 {
            // Each ring one label further out than the last.
            let dx = gap + ring * (w + gap);
            let dy = gap + ring * (h + gap);
            let mut candidates = [
                (ax + dx, ay - h / 2),
                (ax - dx - w, ay - h / 2),
                (ax - w / 2, ay - dy - h),
                (ax - w / 2, ay + dy),
                (ax + dx, ay - dy - h),
                (ax - dx - w, ay - dy - h),
                (ax + dx, ay + dy),
                (ax - dx - w, ay + dy),
            ];
            if first == Side::Above {
                candidates.swap(0, 2);
                candidates.swap(1, 3);
            }
            for (x, y) in candidates {
                let b = LabelBox {
                    text: text.to_string(),
                    x0: x,
                    y0: y,
                    x1: x + w,
                    y1: y + h,
                };
                let (bx0, by0, bx1, by1) = self.bounds;
                let inside = b.x0 >= bx0 && b.y0 >= by0 && b.x1 <= bx1 && b.y1 <= by1;
                let taken = self.reserved.iter().chain(&self.placed);
                if inside && !taken.into_iter().any(|p| p.intersects(&b)) {
                    self.placed.push(b);
                    return Some((x, y));
                }
            }
        }
        None
    }

    /// The labels placed, in order (not the boxes reserved).
    pub fn boxes(&self) -> &[LabelBox] {
        &self.placed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_never_overlap_and_go_where_there_is_room() {
        let mut p = Placer::new((0, 0, 400, 300));
        // Ten labels at one anchor: each finds its own place or none.
        let placed: Vec<_> = (0..10)
            .filter_map(|k| p.place(&format!("label {k}"), (200, 150), (60, 14)))
            .collect();
        assert!(placed.len() >= 8, "{placed:?}");
        let boxes = p.boxes();
        for (i, a) in boxes.iter().enumerate() {
            for b in &boxes[i + 1..] {
                assert!(!a.intersects(b), "{a:?} {b:?}");
            }
        }
        // The first goes to the right of its anchor.
        assert_eq!(placed[0], (208, 143));
        // Near an edge, it goes where it fits.
        let mut p = Placer::new((0, 0, 400, 300));
        let (x, _) = p.place("right edge", (395, 150), (60, 14)).unwrap();
        assert!(x + 60 <= 400 && x < 395);
        // A reserved box (a legend) is kept clear, and is not a label.
        let mut p = Placer::new((0, 0, 400, 300));
        let legend = LabelBox {
            text: "legend".into(),
            x0: 200,
            y0: 130,
            x1: 300,
            y1: 170,
        };
        p.reserve(legend.clone());
        p.place("beside", (200, 150), (60, 14)).unwrap();
        assert_eq!(p.boxes().len(), 1);
        assert!(!p.boxes()[0].intersects(&legend), "{:?}", p.boxes());
    }

    fn pass(t: f64, aircraft: usize, o: usize, d: f64, at: (f64, f64)) -> Option<Encounter> {
        Some(Encounter {
            time_s: t,
            aircraft,
            other: o,
            distance_m: d,
            east_north_m: at,
        })
    }

    #[test]
    fn the_passes_of_obstacles_side_by_side_are_one_panel() {
        let scenario = crate::scenario_files::load("obstacles").unwrap();
        let encounters = Encounters {
            closest: Some(Encounter {
                time_s: 30.0,
                aircraft: 1,
                other: 2,
                distance_m: 20.0,
                east_north_m: (0.0, 700.0),
            }),
            passes: vec![
                pass(28.0, 1, 0, 12.0, (-40.0, 690.0)),
                pass(29.0, 2, 1, 8.0, (-20.0, 700.0)),
                pass(140.0, 0, 2, 30.0, (1400.0, 2350.0)),
            ],
        };
        let z = zooms(&scenario, &encounters);
        assert_eq!(z.len(), 2, "{z:?}");
        // The two passed at the closest approach are in its panel, the closest named.
        assert_eq!(
            z[0].lines,
            [
                "closest: aircraft 1 and 2, 20.0 m apart at 30.0 s",
                "obstacles 0, 1: aircraft 2 8.0 m clear at 29.0 s"
            ]
        );
        assert!(z[0].contains((0.0, 700.0)));
        assert_eq!(z[0].obstacles, [0, 1]);
        // The third on its own.
        assert_eq!(z[1].obstacles, [2]);
        assert_eq!(
            z[1].title(),
            "obstacle 2: aircraft 0 30.0 m clear at 140.0 s"
        );
        assert!(z[1].contains((1400.0, 2350.0)));
    }

    #[test]
    fn obstacle_lists_are_ranges() {
        assert_eq!(ranges(&[0, 1, 2, 3, 4, 5, 6, 7]), "0-7");
        assert_eq!(ranges(&[0, 1, 3, 5, 6, 7, 9]), "0, 1, 3, 5-7, 9");
    }
}
