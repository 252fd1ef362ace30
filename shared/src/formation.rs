//! Formation geometry: the shapes a formation can take, the two ways of keeping it, and the slot
//! offsets that say where each aircraft belongs.
//!
//! Offsets live in the *formation frame*: x forward along the formation's course, y to the right,
//! z down, in metres, centred on slot 0. With the built-in shapes slot 0 is the leader's and sits
//! at the origin; the others trail behind it. [`slot_to_ned`] turns an offset into a NED
//! displacement for a given course. Formations stay level: only the course (yaw) rotates them.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The shape of a formation; `spacing_m` scales the built-in ones.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FormationShape {
    /// A V (chevron): the leader ahead, the others in pairs behind and to either side, each pair
    /// one spacing further back and further out than the one before.
    Triangle,
    /// Side by side: the leader in the middle, the others alternately left and right.
    LineAbreast,
    /// In trail: each aircraft one spacing behind the one before.
    Column,
    /// Offsets given one by one.
    Custom,
}

impl FormationShape {
    /// The name used in scenario files (`triangle`, `line_abreast`, `column`, `custom`).
    pub fn name(self) -> &'static str {
        match self {
            FormationShape::Triangle => "triangle",
            FormationShape::LineAbreast => "line_abreast",
            FormationShape::Column => "column",
            FormationShape::Custom => "custom",
        }
    }
}

/// How the formation is held together.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Architecture {
    /// Aircraft 0 tracks the reference; every other aircraft tracks its slot, an offset in the
    /// leader's frame, along the leader's predicted path.
    LeaderFollower,
    /// Every aircraft, aircraft 0 included, tracks its slot around a virtual point that moves along
    /// the reference.
    VirtualStructure,
}

impl Architecture {
    /// The name used in scenario files (`leader_follower`, `virtual_structure`).
    pub fn name(self) -> &'static str {
        match self {
            Architecture::LeaderFollower => "leader_follower",
            Architecture::VirtualStructure => "virtual_structure",
        }
    }
}

/// A formation that cannot be laid out.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FormationError {
    /// A formation needs at least one aircraft.
    #[error("a formation needs at least one aircraft")]
    NoVehicles,
    /// The spacing of a built-in shape is zero, negative or not a finite number.
    #[error("spacing must be a positive finite number of metres, got {0}")]
    BadSpacing(f64),
    /// A custom formation was given a different number of offsets than it has aircraft.
    #[error("{vehicles} aircraft but {offsets} custom offsets")]
    CustomCountMismatch {
        /// Number of aircraft.
        vehicles: usize,
        /// Number of offsets given.
        offsets: usize,
    },
    /// A custom offset has a NaN or infinite component.
    #[error("custom offset {0} is not a finite vector")]
    OffsetNotFinite(usize),
}

/// Slot offsets in the formation frame: x forward, y right, z down (m); index 0 is the leader's
/// slot (0,0,0) for the built-in shapes.
///
/// Triangle: vehicle 2k-1 at (-k s, -k s, 0), vehicle 2k at (-k s, +k s, 0). Line abreast:
/// (0, -k s, 0) and (0, +k s, 0) alternating. Column: vehicle k at (-k s, 0, 0). Custom: `custom`
/// as given, whose length must equal `count`; the built-in shapes ignore `custom` and the custom
/// shape ignores `spacing_m`.
pub fn slot_offsets(
    shape: FormationShape,
    count: usize,
    spacing_m: f64,
    custom: &[Vector3<f64>],
) -> Result<Vec<Vector3<f64>>, FormationError> {
    if count == 0 {
        return Err(FormationError::NoVehicles);
    }
    // Rank k = ceil(i / 2) for the V and the line; odd indices go left (-y), even ones right.
    let rank = |i: usize| i.div_ceil(2) as f64;
    let side = |i: usize| if i % 2 == 1 { -1.0 } else { 1.0 };
    let place: fn(usize, f64, f64, f64) -> Vector3<f64> = match shape {
        FormationShape::Triangle => |_, k, side, s| Vector3::new(-k * s, side * k * s, 0.0),
        FormationShape::LineAbreast => |_, k, side, s| Vector3::new(0.0, side * k * s, 0.0),
        FormationShape::Column => |i, _, _, s| Vector3::new(-(i as f64) * s, 0.0, 0.0),
        FormationShape::Custom => {
            if custom.len() != count {
                return Err(FormationError::CustomCountMismatch {
                    vehicles: count,
                    offsets: custom.len(),
                });
            }
            if let Some(i) = custom.iter().position(|o| !o.iter().all(|v| v.is_finite())) {
                return Err(FormationError::OffsetNotFinite(i));
            }
            return Ok(custom.to_vec());
        }
    };
    if !(spacing_m.is_finite() && spacing_m > 0.0) {
        return Err(FormationError::BadSpacing(spacing_m));
    }
    Ok((0..count)
        .map(|i| place(i, rank(i), side(i), spacing_m))
        .collect())
}

/// Smallest distance between two slots (m); `f64::INFINITY` for fewer than two.
pub fn min_slot_distance(slots: &[Vector3<f64>]) -> f64 {
    closest_pair(slots).map_or(f64::INFINITY, |(_, _, d)| d)
}

/// The two slots that are closest together and their distance (m), `None` for fewer than two.
/// A NaN distance counts as closest, so that a broken offset is reported rather than skipped.
pub fn closest_pair(slots: &[Vector3<f64>]) -> Option<(usize, usize, f64)> {
    let mut best: Option<(usize, usize, f64)> = None;
    for (i, a) in slots.iter().enumerate() {
        for (j, b) in slots.iter().enumerate().skip(i + 1) {
            let d = (a - b).norm();
            if d.is_nan() {
                return Some((i, j, d));
            }
            if best.is_none_or(|(_, _, bd)| d < bd) {
                best = Some((i, j, d));
            }
        }
    }
    best
}

/// The rotation taking formation-frame offsets to NED for a formation heading `course_rad` (yaw
/// only; formations stay level): forward maps to the course direction, right to 90 degrees
/// clockwise of it, down stays down.
pub fn slot_to_ned(offset: &Vector3<f64>, course_rad: f64) -> Vector3<f64> {
    let (sin, cos) = course_rad.sin_cos();
    Vector3::new(
        cos * offset.x - sin * offset.y,
        sin * offset.x + cos * offset.y,
        offset.z,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    #[test]
    fn triangle_is_a_chevron_with_the_leader_ahead() {
        let s = slot_offsets(FormationShape::Triangle, 5, 30.0, &[]).unwrap();
        assert_eq!(
            s,
            vec![
                v(0.0, 0.0, 0.0),
                v(-30.0, -30.0, 0.0),
                v(-30.0, 30.0, 0.0),
                v(-60.0, -60.0, 0.0),
                v(-60.0, 60.0, 0.0),
            ]
        );
        // Leader to a wingman is s*sqrt(2); the two wingmen of a rank are 2s apart.
        assert!((min_slot_distance(&s) - 30.0 * 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn line_abreast_and_column() {
        let s = slot_offsets(FormationShape::LineAbreast, 4, 20.0, &[]).unwrap();
        assert_eq!(
            s,
            vec![
                v(0.0, 0.0, 0.0),
                v(0.0, -20.0, 0.0),
                v(0.0, 20.0, 0.0),
                v(0.0, -40.0, 0.0)
            ]
        );
        let c = slot_offsets(FormationShape::Column, 3, 25.0, &[]).unwrap();
        assert_eq!(
            c,
            vec![v(0.0, 0.0, 0.0), v(-25.0, 0.0, 0.0), v(-50.0, 0.0, 0.0)]
        );
        assert_eq!(min_slot_distance(&s), 20.0);
        assert_eq!(min_slot_distance(&c), 25.0);
    }

    #[test]
    fn custom_offsets_are_taken_as_given_and_counted() {
        let offsets = [v(0.0, 0.0, 0.0), v(-10.0, 5.0, -2.0)];
        let s = slot_offsets(FormationShape::Custom, 2, f64::NAN, &offsets).unwrap();
        assert_eq!(s, offsets.to_vec());
        assert_eq!(
            slot_offsets(FormationShape::Custom, 3, 1.0, &offsets),
            Err(FormationError::CustomCountMismatch {
                vehicles: 3,
                offsets: 2
            })
        );
        let bad = [v(0.0, 0.0, 0.0), v(f64::NAN, 0.0, 0.0)];
        assert_eq!(
            slot_offsets(FormationShape::Custom, 2, 1.0, &bad),
            Err(FormationError::OffsetNotFinite(1))
        );
    }

    #[test]
    fn bad_counts_and_spacings_are_refused() {
        assert_eq!(
            slot_offsets(FormationShape::Triangle, 0, 30.0, &[]),
            Err(FormationError::NoVehicles)
        );
        for s in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                slot_offsets(FormationShape::Column, 2, s, &[]),
                Err(FormationError::BadSpacing(_))
            ));
        }
    }

    #[test]
    fn min_distance_of_fewer_than_two_is_infinite_and_nan_is_reported() {
        assert_eq!(min_slot_distance(&[]), f64::INFINITY);
        assert_eq!(min_slot_distance(&[v(1.0, 2.0, 3.0)]), f64::INFINITY);
        let s = [v(0.0, 0.0, 0.0), v(0.0, 0.0, 5.0), v(f64::NAN, 0.0, 0.0)];
        assert!(min_slot_distance(&s).is_nan());
        let s = [v(0.0, 0.0, 0.0), v(0.0, 0.0, 5.0), v(0.0, 1.0, 5.0)];
        assert_eq!(closest_pair(&s), Some((1, 2, 1.0)));
    }

    #[test]
    fn slot_to_ned_rotates_by_the_course_only() {
        let o = v(10.0, 3.0, -2.0);
        let north = slot_to_ned(&o, 0.0);
        assert_eq!(north, o);
        // Flying east, forward is east and right is south.
        let east = slot_to_ned(&o, FRAC_PI_2);
        assert!((east - v(-3.0, 10.0, -2.0)).norm() < 1e-12);
        // Rotation keeps lengths and the down component.
        for k in 0..16 {
            let chi = k as f64 * 0.7 - 3.0;
            let r = slot_to_ned(&o, chi);
            assert!((r.norm() - o.norm()).abs() < 1e-12);
            assert_eq!(r.z, o.z);
        }
    }
}
