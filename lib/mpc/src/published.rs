//! A plan as it crosses processes: [`TimedPlan`] to and from the fixed-layout
//! [`PredictedPathSample`], number for number, so that an MPC in another process plans against
//! exactly the plan its neighbour computed.

use crate::guidance::TimedPlan;
use nalgebra::Vector3;
use shared::samples::{PATH_CAPACITY, PredictedPathSample, Stamp};
use thiserror::Error;

/// Why a plan does not fit a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum PublishError {
    /// More steps than the sample holds.
    #[error("a plan of {steps} steps does not fit a path sample of {capacity}")]
    TooLong {
        /// Steps of the plan.
        steps: usize,
        /// The sample's capacity.
        capacity: usize,
    },
    /// The plan's vectors disagree on its length.
    #[error("a plan whose positions, velocities and inputs disagree on its length")]
    Inconsistent,
}

/// The sample of aircraft `vehicle`'s `plan`.
pub fn path_sample(
    stamp: Stamp,
    vehicle: u32,
    plan: &TimedPlan,
) -> Result<PredictedPathSample, PublishError> {
    let p = &plan.plan;
    let n = p.accelerations_ned_mps2.len();
    if n > PATH_CAPACITY {
        return Err(PublishError::TooLong {
            steps: n,
            capacity: PATH_CAPACITY,
        });
    }
    if p.positions_ned_m.len() != n + 1
        || p.velocities_ned_mps.len() != n + 1
        || p.altitude_commands_m.len() != n
        || p.altitude_loop_integrals.len() != n + 1
    {
        return Err(PublishError::Inconsistent);
    }
    let mut s = PredictedPathSample::empty(stamp, vehicle);
    s.steps = n as u32;
    s.start_time_s = plan.start_time_s;
    s.step_s = plan.step_s;
    for k in 0..=n {
        s.positions_ned_m[k] = p.positions_ned_m[k].into();
        s.velocities_ned_mps[k] = p.velocities_ned_mps[k].into();
        s.altitude_loop_integrals[k] = p.altitude_loop_integrals[k];
    }
    for k in 0..n {
        s.accelerations_ned_mps2[k] = p.accelerations_ned_mps2[k].into();
        s.altitude_commands_m[k] = p.altitude_commands_m[k];
    }
    Ok(s)
}

/// The plan a (validated) sample carries.
pub fn plan_from_sample(s: &PredictedPathSample) -> TimedPlan {
    let mut plan = TimedPlan::default();
    plan_from_sample_into(s, &mut plan);
    plan
}

/// [`plan_from_sample`] into `plan`, its storage reused: no heap call once it has held a plan
/// this long (the MPC process's steady state).
pub fn plan_from_sample_into(s: &PredictedPathSample, plan: &mut TimedPlan) {
    let n = (s.steps as usize).min(PATH_CAPACITY);
    plan.start_time_s = s.start_time_s;
    plan.step_s = s.step_s;
    let p = &mut plan.plan;
    let vectors = |from: &[_], to: &mut Vec<Vector3<f64>>| {
        to.clear();
        to.extend(from.iter().map(|&v| Vector3::from(v)));
    };
    vectors(&s.positions_ned_m[..=n], &mut p.positions_ned_m);
    vectors(&s.velocities_ned_mps[..=n], &mut p.velocities_ned_mps);
    vectors(
        &s.accelerations_ned_mps2[..n],
        &mut p.accelerations_ned_mps2,
    );
    p.altitude_commands_m.clear();
    p.altitude_commands_m
        .extend_from_slice(&s.altitude_commands_m[..n]);
    p.altitude_loop_integrals.clear();
    p.altitude_loop_integrals
        .extend_from_slice(&s.altitude_loop_integrals[..=n]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::problem::AgentPlan;

    fn plan(steps: usize) -> TimedPlan {
        let v = |k: usize| Vector3::new(k as f64 * 0.1, -(k as f64) / 3.0, 1e-300 * k as f64);
        TimedPlan {
            start_time_s: 12.305,
            step_s: 0.5,
            plan: AgentPlan {
                positions_ned_m: (0..=steps).map(v).collect(),
                velocities_ned_mps: (0..=steps).map(|k| v(k) * 7.0).collect(),
                accelerations_ned_mps2: (0..steps).map(|k| v(k) / 9.0).collect(),
                altitude_commands_m: (0..steps).map(|k| 100.0 + k as f64 / 7.0).collect(),
                altitude_loop_integrals: (0..=steps).map(|k| k as f64 / 11.0).collect(),
            },
        }
    }

    #[test]
    fn a_plan_crosses_bit_for_bit() {
        for steps in [1, 20, PATH_CAPACITY] {
            let p = plan(steps);
            let s = path_sample(Stamp::default(), 2, &p).unwrap();
            assert_eq!(s.validate(3), Ok(()));
            assert_eq!(plan_from_sample(&s), p);
        }
        // Into a plan that held a longer one: the same plan, the storage kept.
        let mut into = plan(PATH_CAPACITY);
        let capacity = into.plan.positions_ned_m.capacity();
        let p = plan(20);
        plan_from_sample_into(&path_sample(Stamp::default(), 1, &p).unwrap(), &mut into);
        assert_eq!(into, p);
        assert_eq!(into.plan.positions_ned_m.capacity(), capacity);
    }

    #[test]
    fn a_plan_too_long_or_inconsistent_is_refused() {
        assert_eq!(
            path_sample(Stamp::default(), 0, &plan(PATH_CAPACITY + 1)),
            Err(PublishError::TooLong {
                steps: PATH_CAPACITY + 1,
                capacity: PATH_CAPACITY
            })
        );
        let mut p = plan(5);
        p.plan.altitude_commands_m.pop();
        assert_eq!(
            path_sample(Stamp::default(), 0, &p),
            Err(PublishError::Inconsistent)
        );
    }
}
