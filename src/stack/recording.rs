//! Collecting the recording: the launcher subscribes to every state, command, plan and MPC
//! cycle; it hands each to the run's recorder, puts the states together tick by tick, and at the
//! end makes the same [`Recording`] the in-process run makes.

use crate::exchange_record::ExchangeRecord;
use crate::formation_run::{MpcCycle, Recording, vehicle_period_histogram};
use crate::recorder::Recorder;
use links::LinkCount;
use mpc::{NeighbourUse, SolveRecord};
use runtime::ipc::Checked;
use runtime::transport::TransportError;
use runtime::transport::received;
use shared::VehicleState;
use shared::samples::{
    ActuatorSample, GuidanceSample, IpcCounts, MpcCycleSample, PredictedPathSample,
    VehicleStateSample,
};
use shared::scenario::{MpcMode, Scenario};
use std::collections::BTreeMap;

/// Everything the launcher subscribes to besides status and statistics: the states and MPC
/// cycles it records, and the commands and plans it counts.
pub(super) struct Inboxes {
    pub(super) states: Vec<Checked<VehicleStateSample>>,
    pub(super) cycles: Vec<Checked<MpcCycleSample>>,
    pub(super) actuators: Vec<Checked<ActuatorSample>>,
    pub(super) guidance: Vec<Checked<GuidanceSample>>,
    pub(super) paths: Vec<Checked<PredictedPathSample>>,
}

impl Inboxes {
    /// Takes every queued command and plan (counted by their subscribers) and hands it to
    /// `recorder`; true if any came.
    fn drain_commands(&mut self, recorder: &mut dyn Recorder) -> Result<bool, TransportError> {
        let mut any = false;
        for inbox in &mut self.actuators {
            while let Some(s) = inbox.take()? {
                recorder.actuator(&s);
                any = true;
            }
        }
        for inbox in &mut self.guidance {
            while let Some(s) = inbox.take()? {
                recorder.guidance(&s);
                any = true;
            }
        }
        for inbox in &mut self.paths {
            while let Some(s) = inbox.take()? {
                recorder.path(&s);
                any = true;
            }
        }
        Ok(any)
    }

    /// The launcher's own receiving, per sample kind ([`shared::samples::IPC_KINDS`] order).
    pub(super) fn traffic(&self) -> [IpcCounts; 4] {
        [
            received(self.states.iter()),
            received(self.actuators.iter()),
            received(self.guidance.iter()),
            received(self.paths.iter()),
        ]
    }
}

/// The recording as it comes in: complete ticks in order, the ticks still missing an
/// aircraft's state, and the MPC cycles by cycle number.
pub(super) struct Collector {
    vehicles: usize,
    /// Every aircraft's state, tick by tick, from tick 0 with no gap.
    pub(super) states: Vec<Vec<VehicleState>>,
    pending: BTreeMap<u64, Vec<Option<VehicleState>>>,
    cycles: BTreeMap<u64, Vec<MpcCycleSample>>,
    /// Decentralized: what the MPCs knew of each other, from their cycle records (the same
    /// record the in-process run keeps).
    exchange: Option<ExchangeRecord>,
    /// The newest counts of each link, by receiver then sender.
    link_counts: Vec<Vec<LinkCount>>,
    period_s: f64,
    ticks: usize,
}

impl Collector {
    /// An empty recording of `ticks` ticks of `period_s` of the aircraft of `scenario`.
    pub(super) fn new(scenario: &Scenario, ticks: usize, period_s: f64) -> Self {
        let vehicles = scenario.vehicles.len();
        Self {
            vehicles,
            states: Vec::with_capacity(ticks),
            pending: BTreeMap::new(),
            cycles: BTreeMap::new(),
            exchange: (scenario.mpc.mode == MpcMode::Decentralized)
                .then(|| ExchangeRecord::new(vehicles, scenario.links.is_some())),
            link_counts: vec![vec![LinkCount::default(); vehicles]; vehicles],
            period_s,
            ticks,
        }
    }

    /// Notes what cycle record `c` says its aircraft knew of the others.
    fn note_exchange(&mut self, c: &MpcCycleSample) {
        let Some(x) = self.exchange.as_mut() else {
            return;
        };
        let i = c.instance as usize;
        if i >= self.vehicles {
            return;
        }
        let mut uses = Vec::new();
        for (j, r) in c.neighbours.iter().enumerate().take(self.vehicles) {
            if j == i {
                continue;
            }
            if let Some(fate) = r.fate() {
                x.note_fate(j, i, r.fate_sent_s, &fate);
            }
            if r.held == 1 {
                uses.push(NeighbourUse {
                    aircraft: i,
                    neighbour: j,
                    age_s: (r.aged == 1).then_some(r.age_s),
                    margin_m: 0.0,
                });
            }
            self.link_counts[i][j] = r.count;
        }
        x.note_cycle(c.stamp.source_seq as f64 * self.period_s, &[i], &uses);
    }

    /// Takes every queued sample of `inboxes`, handing each to `recorder`; calls `on_tick` with
    /// the number of complete ticks each time one completes. True if anything came.
    pub(super) fn take(
        &mut self,
        inboxes: &mut Inboxes,
        recorder: &mut dyn Recorder,
        mut on_tick: impl FnMut(usize),
    ) -> Result<bool, TransportError> {
        let mut progressed = false;
        for (i, inbox) in inboxes.states.iter_mut().enumerate() {
            while let Some(s) = inbox.take()? {
                let row = self
                    .pending
                    .entry(s.stamp.seq)
                    .or_insert_with(|| vec![None; self.vehicles]);
                row[i] = Some(s.state());
                recorder.state(&s);
                progressed = true;
            }
        }
        // Complete rows move to the recording in tick order.
        while let Some(entry) = self.pending.first_entry() {
            if *entry.key() != self.states.len() as u64 || entry.get().iter().any(Option::is_none) {
                break;
            }
            let row = entry.remove();
            self.states.push(row.into_iter().flatten().collect());
            on_tick(self.states.len());
        }
        progressed |= inboxes.drain_commands(recorder)?;
        for inbox in inboxes.cycles.iter_mut() {
            while let Some(c) = inbox.take()? {
                self.note_exchange(&c);
                self.cycles.entry(c.stamp.seq).or_default().push(c);
                progressed = true;
            }
        }
        Ok(progressed)
    }

    /// The finished recording: the MPC cycles of the recorded ticks, each cycle's parts (one
    /// per MPC process) put together.
    pub(super) fn into_recording(mut self, period_s: f64) -> Recording {
        let counts = &self.link_counts;
        if let Some(x) = self.exchange.as_mut() {
            x.finish(self.ticks as f64 * self.period_s, |from, to| {
                counts.get(to).and_then(|c| c.get(from)).copied()
            });
        }
        let recorded_ticks = self.states.len() as u64;
        let mpc_cycles = self
            .cycles
            .into_values()
            .filter(|parts| parts[0].stamp.source_seq < recorded_ticks)
            .map(|parts| mpc_cycle(parts, period_s))
            .collect();
        Recording {
            sample_period_s: period_s,
            states: self.states,
            mpc_cycles,
            vehicle_period_ns: vehicle_period_histogram(),
            exchange: self.exchange,
        }
    }
}

/// One MPC cycle from the records of the processes that ran it.
fn mpc_cycle(mut parts: Vec<MpcCycleSample>, period_s: f64) -> MpcCycle {
    parts.sort_by_key(|c| c.instance);
    // A restarted MPC may have published the same cycle as its dead incarnation.
    parts.dedup_by_key(|c| c.instance);
    let solves: Vec<SolveRecord> = parts
        .iter()
        .flat_map(|c| {
            (0..c.solves as usize).map(|s| SolveRecord {
                solved: c.solved[s] == 1,
                failure: None,
                iterations: c.iterations[s],
                max_slack_m: c.max_slack_m[s],
                solver_time_s: c.solver_time_s[s],
            })
        })
        .collect();
    MpcCycle {
        time_s: parts[0].stamp.source_seq as f64 * period_s,
        solves,
        compute_s: parts.iter().map(|c| c.compute_ns).max().unwrap_or(0) as f64 * 1e-9,
    }
}
