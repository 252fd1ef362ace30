//! Collecting the recording: the launcher subscribes to every state, command, plan and MPC
//! cycle; it hands each to the run's recorder, puts the states together tick by tick, and at the
//! end makes the same [`Recording`] the in-process run makes.

use crate::recorder::Recorder;
use crate::recording::{MpcCycle, Recording, RowAssembler};
use links::LinkCount;
use mpc::{NeighbourUse, SolveRecord};
use runtime::ipc::Checked;
use runtime::transport::TransportError;
use runtime::transport::received;
use shared::samples::{
    ActuatorSample, GuidanceSample, IpcCounts, MpcCycleSample, PlantCheckpointSample,
    PredictedPathSample, VehicleStateSample,
};
use shared::scenario::Scenario;
use shared::topic::Sample;
use std::collections::BTreeMap;

/// Everything the launcher subscribes to besides status and statistics: the states and MPC
/// cycles it records, and the commands and plans it counts.
pub(super) struct Inboxes {
    /// The states recorded: the truth (with sensors, the sim's truth topics).
    pub(super) states: Vec<Checked<VehicleStateSample>>,
    /// With sensors, the navigation estimates the controllers read, for the estimation
    /// figures; empty without.
    pub(super) estimates: Vec<Checked<VehicleStateSample>>,
    pub(super) cycles: Vec<Checked<MpcCycleSample>>,
    pub(super) actuators: Vec<Checked<ActuatorSample>>,
    pub(super) guidance: Vec<Checked<GuidanceSample>>,
    pub(super) paths: Vec<Checked<PredictedPathSample>>,
    /// The sim's plant checkpoints: what a restarted sim resumes from.
    pub(super) checkpoints: Vec<Checked<PlantCheckpointSample>>,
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

/// An MPC cycle still missing a part this long after a newer cycle came (in cycles) will not
/// get it: the process that ran that part died. It goes to the recording as it is.
const CYCLE_PARTS_WAIT: u64 = 20;

/// The recording as it comes in: the ticks still missing an aircraft's state, the MPC cycles
/// still missing a part, and the [`Recording`] that takes the complete ones in order. Its
/// memory does not grow with the run: only those short queues and the recording's running
/// figures.
pub(super) struct Collector {
    vehicles: usize,
    /// Every complete tick, from tick 0 with no gap.
    pub(super) recording: Recording,
    rows: RowAssembler,
    /// Each aircraft's two newest plant checkpoints.
    checkpoints: Vec<[Option<PlantCheckpointSample>; 2]>,
    cycles: BTreeMap<u64, Vec<MpcCycleSample>>,
    /// The first cycle number not yet handed to the recording: an older part is a restarted
    /// MPC's repeat of a cycle already recorded.
    next_cycle: u64,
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
            recording: Recording::new(scenario, period_s, scenario.links.is_some()),
            rows: RowAssembler::new(vehicles),
            checkpoints: vec![[None; 2]; vehicles],
            cycles: BTreeMap::new(),
            next_cycle: 0,
            link_counts: vec![vec![LinkCount::default(); vehicles]; vehicles],
            period_s,
            ticks,
        }
    }

    /// Ticks recorded so far.
    pub(super) fn recorded(&self) -> usize {
        self.recording.ticks()
    }

    /// The newest tick every aircraft has a checkpoint of, and those checkpoints' bytes in
    /// aircraft order: what a restarted sim is given to resume from.
    pub(super) fn resume_point(&self) -> Option<(u64, Vec<u8>)> {
        let newest = |tick: u64| {
            self.checkpoints
                .iter()
                .map(|slots| {
                    slots
                        .iter()
                        .flatten()
                        .find(|c| c.stamp.seq == tick)
                        .copied()
                })
                .collect::<Option<Vec<_>>>()
        };
        let ticks = self
            .checkpoints
            .first()?
            .iter()
            .flatten()
            .map(|c| c.stamp.seq);
        let tick = ticks.filter(|&t| newest(t).is_some()).max()?;
        let bytes = newest(tick)?
            .iter()
            .flat_map(|c| c.as_bytes().to_vec())
            .collect();
        Some((tick, bytes))
    }

    /// Notes what cycle record `c` says its aircraft knew of the others.
    fn note_exchange(&mut self, c: &MpcCycleSample) {
        let Some(x) = self.recording.exchange.as_mut() else {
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
        for inbox in inboxes.estimates.iter_mut() {
            while let Some(s) = inbox.take()? {
                self.recording.estimate(&s);
                recorder.estimate(&s);
                progressed = true;
            }
        }
        for inbox in inboxes.states.iter_mut() {
            while let Some(s) = inbox.take()? {
                // A dead sim's late state is neither recorded nor logged.
                if self.rows.push(&s) {
                    recorder.state(&s);
                }
                progressed = true;
            }
        }
        // Whole rows move to the recording in tick order.
        while let Some(row) = self.rows.pop() {
            self.recording.take_row(&row);
            on_tick(self.recording.ticks());
        }
        for inbox in inboxes.checkpoints.iter_mut() {
            while let Some(c) = inbox.take()? {
                if let Some(slots) = self.checkpoints.get_mut(c.vehicle as usize)
                    && slots[1].is_none_or(|s| s.stamp.seq < c.stamp.seq)
                {
                    *slots = [slots[1], Some(c)];
                }
            }
        }
        progressed |= inboxes.drain_commands(recorder)?;
        let parts = inboxes.cycles.len();
        for inbox in inboxes.cycles.iter_mut() {
            while let Some(c) = inbox.take()? {
                self.note_exchange(&c);
                if c.stamp.seq >= self.next_cycle {
                    self.cycles.entry(c.stamp.seq).or_default().push(c);
                }
                progressed = true;
            }
        }
        self.flush_cycles(parts, false, recorder);
        Ok(progressed)
    }

    /// Hands the recording, in order, every cycle of a recorded tick that has all its `parts`
    /// (or waited long enough, or `all` at the end).
    fn flush_cycles(&mut self, parts: usize, all: bool, recorder: &mut dyn Recorder) {
        let newest = self.cycles.last_key_value().map_or(0, |(k, _)| *k);
        while let Some(entry) = self.cycles.first_entry() {
            let seq = *entry.key();
            let cycle = entry.get();
            if cycle[0].stamp.source_seq >= self.recording.ticks() as u64 {
                if all {
                    // Beyond the recorded ticks: not part of the recording.
                    entry.remove();
                    continue;
                }
                break;
            }
            let mut instances: Vec<u32> = cycle.iter().map(|c| c.instance).collect();
            instances.sort_unstable();
            instances.dedup();
            if !all && instances.len() < parts && newest < seq + CYCLE_PARTS_WAIT {
                break;
            }
            let c = mpc_cycle(entry.remove(), self.period_s);
            recorder.mpc_cycle(&c);
            self.recording.push_cycle(&c);
            self.next_cycle = seq + 1;
        }
    }

    /// The finished recording: the MPC cycles of the recorded ticks still waiting go in.
    pub(super) fn into_recording(mut self, parts: usize, recorder: &mut dyn Recorder) -> Recording {
        self.flush_cycles(parts, true, recorder);
        let counts = &self.link_counts;
        if let Some(x) = self.recording.exchange.as_mut() {
            x.finish(self.ticks as f64 * self.period_s, |from, to| {
                counts.get(to).and_then(|c| c.get(from)).copied()
            });
        }
        self.recording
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
