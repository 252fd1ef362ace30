//! The plans the decentralized MPCs exchange, over the scenario's link model: the one rule of
//! what is sent when, how far it goes and when it is due, that every executor applies (the
//! in-process run, and each aircraft's `mpc_proc` in lockstep and in realtime).
//!
//! - The plan of aircraft j's MPC cycle c (run at tick m) is sent when its command takes
//!   effect, at tick [`Timeline::effective_tick`]`(m)` (time t_m plus the compute delay), with
//!   sequence number c.
//! - Its link to aircraft i judges it ([`links::Link::judge`]) at the distance between the two
//!   aircraft's plans at that time (0 while i has no plan of its own yet).
//! - Delivered, it is due its delay later, in whole ticks (lockstep, in process) or in
//!   nanoseconds (realtime); before each of its MPC cycles an aircraft takes, from each other
//!   aircraft, the newest plan due ([`FormationMpc::deliver_plan`]).
//!
//! With a perfect link (no delay) a plan is due before the next cycle, as without a model.

use crate::controller::{FormationMpc, MpcError};
use crate::guidance::TimedPlan;
use links::{Fate, Inbound, LinkCount, LinkTable};
use shared::schedule::Timeline;

/// The links into the aircraft one MPC plans for: one [`Inbound`] per owned aircraft.
#[derive(Debug, Clone)]
pub struct PlanLinks {
    inbound: Vec<Inbound<TimedPlan>>,
}

impl PlanLinks {
    /// The links of `table` into each of `receivers` (of `aircraft` aircraft in all).
    pub fn new(table: &LinkTable, aircraft: usize, receivers: &[usize]) -> Self {
        Self {
            inbound: receivers
                .iter()
                .map(|&i| Inbound::new(table, aircraft, i as u32))
                .collect(),
        }
    }

    /// The sequence number of the plans of the MPC cycle at tick `m`: the cycle's index.
    pub fn seq(timeline: &Timeline, m: u64) -> u64 {
        m / timeline.ticks_per_mpc_cycle()
    }

    /// The time the plans of the MPC cycle at tick `m` are sent (s): when its commands take
    /// effect.
    pub fn sent_time_s(timeline: &Timeline, compute_delay_s: f64, m: u64) -> f64 {
        timeline.time_s(m) + compute_delay_s
    }

    /// Offers `plan`, aircraft `from`'s plan of the MPC cycle at tick `m`, to every receiver
    /// here but `from` itself, sent at `sent_at` in units of `unit_s` of the receivers' clock
    /// (ticks: [`Timeline::effective_tick`]`(m)` and the tick's length). The distance is
    /// taken between `plan` and each receiver's own plan in `mpc`, at the time the plan is
    /// sent. Calls `fate(to, fate)` for each.
    #[allow(clippy::too_many_arguments)]
    pub fn offer(
        &mut self,
        timeline: &Timeline,
        compute_delay_s: f64,
        from: usize,
        m: u64,
        plan: &TimedPlan,
        mpc: &FormationMpc,
        sent_at: u64,
        unit_s: f64,
        mut fate: impl FnMut(usize, Fate),
    ) {
        let t = Self::sent_time_s(timeline, compute_delay_s, m);
        let seq = Self::seq(timeline, m);
        let at = plan.position_at(t);
        for inbound in &mut self.inbound {
            let to = inbound.to() as usize;
            if to == from {
                continue;
            }
            let distance_m = mpc.plans()[to]
                .as_ref()
                .map_or(0.0, |own| (own.position_at(t) - at).norm());
            if let Some(f) = inbound.offer(from as u32, seq, distance_m, sent_at, unit_s, plan) {
                fate(to, f);
            }
        }
    }

    /// Delivers to `mpc`, for each receiver and sender, the newest plan due by `now`.
    pub fn deliver_due(&mut self, now: u64, mpc: &mut FormationMpc) -> Result<(), MpcError> {
        let n = mpc.plans().len();
        for inbound in &mut self.inbound {
            let to = inbound.to();
            for from in (0..n as u32).filter(|&j| j != to) {
                if let Some(arrival) = inbound.take_due(from, now) {
                    mpc.deliver_plan(to as usize, from as usize, arrival.value)?;
                }
            }
        }
        Ok(())
    }

    /// What the link from `from` into `to` did so far.
    pub fn count(&self, from: usize, to: usize) -> Option<LinkCount> {
        self.inbound
            .iter()
            .find(|i| i.to() as usize == to)
            .map(|i| i.count(from as u32))
    }
}
