//! Deadline accounting for a periodic loop (`docs/ARCHITECTURE.md`, "Deadlines"), as pure
//! arithmetic on times the loop measures itself: this module never reads a clock.
//!
//! For cycle k with period T: release r_k = t_0 + k T, start s_k, finish f_k, deadline
//! d_k = r_k + D. A miss is f_k > d_k. A cycle that finishes past later releases skips them (the
//! loop goes on at the next release still ahead, never with a burst of catch-up cycles) and each
//! skipped release is counted. Release jitter s_k - r_k, execution time f_k - s_k and the age of
//! the newest input are kept as histograms.
//!
//! A realtime loop that sleeps until just before its release or its input and then polls
//! ([`crate::release`]) also reports the two costs of that: how late each timed wake-up came,
//! and how long each cycle polled, with the polling's total as a share of a core.

use crate::failsafe::StalenessWatch;
use crate::samples::{
    ExecutionBuckets, IpcCounts, LoopKind, LoopStatsSample, PercentilesNs, Stamp,
};
use crate::time::{MonoTime, SimTime};
use hdrhistogram::Histogram;

/// What a process's allocator has done so far (the counting allocator of the process runtime
/// fills it; all zero where that allocator is not installed).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AllocationCounts {
    /// Calls that reached the system heap (allocations and reallocations).
    pub heap: u64,
    /// Blocks served by the pool.
    pub pool: u64,
    /// The most pool blocks in use at once.
    pub pool_high_water: u64,
}

fn histogram() -> Histogram<u64> {
    // 1 ns to 1000 s at 3 significant digits.
    Histogram::new_with_bounds(1, 1_000_000_000_000, 3).expect("static histogram bounds are valid")
}

fn percentiles(h: &Histogram<u64>) -> PercentilesNs {
    if h.is_empty() {
        return PercentilesNs::default();
    }
    PercentilesNs {
        min: h.min(),
        p50: h.value_at_quantile(0.5),
        p90: h.value_at_quantile(0.9),
        p99: h.value_at_quantile(0.99),
        p999: h.value_at_quantile(0.999),
        max: h.max(),
    }
}

/// One cycle as the loop measured it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleTimes {
    /// Its release.
    pub release: MonoTime,
    /// When it started.
    pub start: MonoTime,
    /// When it finished.
    pub finish: MonoTime,
    /// The simulated time it worked on.
    pub sim_time: SimTime,
    /// How old its newest input was when it started (ns), if it had one.
    pub input_age_ns: Option<u64>,
}

/// The running account of one loop.
#[derive(Debug, Clone)]
pub struct LoopAccount {
    kind: LoopKind,
    instance: u32,
    period_ns: u64,
    deadline_ns: u64,
    cycles: u64,
    misses: u64,
    skipped: u64,
    jitter: Histogram<u64>,
    execution: Histogram<u64>,
    execution_buckets: ExecutionBuckets,
    input_age: Histogram<u64>,
    worst: (u64, SimTime, u64),
    solves: u64,
    solve_failures: u64,
    iterations_max: u64,
    latency: Histogram<u64>,
    ipc: [IpcCounts; 4],
    allocations_at_steady_state: Option<AllocationCounts>,
    allocations_now: AllocationCounts,
    late_inputs: u64,
    failsafe: (u64, u64, MonoTime, MonoTime),
    wake: Histogram<u64>,
    poll: Histogram<u64>,
    polling_ns: u64,
    publish: Histogram<u64>,
    /// The percentiles of jitter, execution, input age, latency, wake-up lateness, polling and
    /// publishing, and the cycle count they were computed at: reading them out walks every
    /// bucket of seven histograms, work the 10 Hz heartbeat of a 200 Hz loop need not do each
    /// time, so they are refreshed once a second and at the end.
    summaries: Option<(u64, [PercentilesNs; 7])>,
}

impl LoopAccount {
    /// The account of loop `kind` number `instance`, with its period and relative deadline.
    pub fn new(kind: LoopKind, instance: u32, period_ns: u64, deadline_ns: u64) -> Self {
        Self {
            kind,
            instance,
            period_ns,
            deadline_ns,
            cycles: 0,
            misses: 0,
            skipped: 0,
            jitter: histogram(),
            execution: histogram(),
            execution_buckets: ExecutionBuckets::default(),
            input_age: histogram(),
            worst: (0, SimTime::ZERO, 0),
            solves: 0,
            solve_failures: 0,
            iterations_max: 0,
            latency: histogram(),
            ipc: [IpcCounts::default(); 4],
            allocations_at_steady_state: None,
            allocations_now: AllocationCounts::default(),
            late_inputs: 0,
            failsafe: (0, 0, MonoTime::ZERO, MonoTime::ZERO),
            wake: histogram(),
            poll: histogram(),
            polling_ns: 0,
            publish: histogram(),
            summaries: None,
        }
    }

    /// Notes the loop's fail-safe so far from its staleness watches (the sim has one per
    /// aircraft): entries and cycles summed, and the latest spell of any.
    pub fn note_failsafe<'a>(&mut self, watches: impl IntoIterator<Item = &'a StalenessWatch>) {
        let (mut entries, mut cycles) = (0, 0);
        let mut latest: Option<(MonoTime, Option<MonoTime>)> = None;
        for w in watches {
            entries += w.entries();
            cycles += w.cycles();
            if let Some(spell) = w.last_spell() {
                // A spell in force outranks ended ones; among equals the later start wins.
                let key = |s: &(MonoTime, Option<MonoTime>)| (s.1.is_none(), s.0);
                if latest.is_none_or(|l| key(&spell) > key(&l)) {
                    latest = Some(spell);
                }
            }
        }
        let (entered, left) = latest.map_or((MonoTime::ZERO, MonoTime::ZERO), |(e, l)| {
            (e, l.unwrap_or(MonoTime::ZERO))
        });
        self.failsafe = (entries, cycles, entered, left);
    }

    /// Notes the process's allocation counts (from the process runtime's `alloc_count::counts`)
    /// after a cycle: the counts when the loop reaches steady state are the baseline the sample
    /// reports against.
    pub fn note_allocations(&mut self, allocations: AllocationCounts) {
        if self.allocations_at_steady_state.is_none()
            && self.cycles >= crate::samples::STEADY_STATE_AFTER
        {
            self.allocations_at_steady_state = Some(allocations);
        }
        self.allocations_now = allocations;
    }

    /// Counts an input that came too late for its cycle (the cycle used the previous one).
    pub fn count_late_input(&mut self) {
        self.late_inputs += 1;
    }

    /// Counts one end-to-end latency measured on receipt of an input (ns).
    pub fn record_latency(&mut self, latency_ns: u64) {
        let _ = self.latency.record(latency_ns.max(1));
    }

    /// Sets the process's traffic for data sample kind `kind` ([`crate::samples::IPC_KINDS`]).
    pub fn set_ipc(&mut self, kind: usize, counts: IpcCounts) {
        if let Some(slot) = self.ipc.get_mut(kind) {
            *slot = counts;
        }
    }

    /// Counts one cycle.
    pub fn record(&mut self, t: &CycleTimes) {
        let jitter = t.start.since(t.release);
        let execution = t.finish.since(t.start);
        // Zero cannot be recorded with a lower bound of 1 ns: count it as 1 ns.
        let _ = self.jitter.record(jitter.max(1));
        let _ = self.execution.record(execution.max(1));
        self.execution_buckets.record(execution);
        if let Some(age) = t.input_age_ns {
            let _ = self.input_age.record(age.max(1));
        }
        if t.finish > t.release.plus(self.deadline_ns) {
            self.misses += 1;
        }
        if execution > self.worst.2 || self.cycles == 0 {
            self.worst = (self.cycles, t.sim_time, execution);
        }
        self.cycles += 1;
    }

    /// Counts how a cycle was woken and waited: `woke_late_ns`, how late its timed wake-up came
    /// after the time it asked for (`None`: it did not sleep), and `polled_ns`, how long it spent
    /// polling (for its release, or its inputs).
    pub fn record_wait(&mut self, woke_late_ns: Option<u64>, polled_ns: u64) {
        if let Some(late) = woke_late_ns {
            let _ = self.wake.record(late.max(1));
        }
        if polled_ns > 0 {
            let _ = self.poll.record(polled_ns);
        }
        self.polling_ns += polled_ns;
    }

    /// Counts how long a cycle took to publish its outputs (`publish_ns`: from its first send to
    /// its last done, part of its execution time).
    pub fn record_publish(&mut self, publish_ns: u64) {
        let _ = self.publish.record(publish_ns.max(1));
    }

    /// Counts releases skipped because a cycle overran them.
    pub fn skipped(&mut self, releases: u64) {
        self.skipped += releases;
    }

    /// Counts an MPC cycle's solves: how many, how many failed, the most iterations of one.
    pub fn record_solves(&mut self, solves: u64, failures: u64, iterations_max: u64) {
        self.solves += solves;
        self.solve_failures += failures;
        self.iterations_max = self.iterations_max.max(iterations_max);
    }

    /// Cycles counted.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// Deadline misses counted.
    pub fn misses(&self) -> u64 {
        self.misses
    }

    /// The percentiles, refreshed if a second of cycles has passed since they were computed (or
    /// `fresh` asks for it).
    fn summaries(&mut self, fresh: bool) -> [PercentilesNs; 7] {
        let every = (1_000_000_000 / self.period_ns.max(1)).max(1);
        match self.summaries {
            Some((at, s)) if !fresh && self.cycles < at + every => s,
            _ => {
                let s = [
                    percentiles(&self.jitter),
                    percentiles(&self.execution),
                    percentiles(&self.input_age),
                    percentiles(&self.latency),
                    percentiles(&self.wake),
                    percentiles(&self.poll),
                    percentiles(&self.publish),
                ];
                self.summaries = Some((self.cycles, s));
                s
            }
        }
    }

    /// The account as a sample, stamped `stamp`; `is_final` marks the loop's last one. The
    /// counters are always current; the percentiles at most a second old (current in the last).
    pub fn sample(&mut self, stamp: Stamp, is_final: bool) -> LoopStatsSample {
        let [jitter, execution, input_age, latency, wake, poll, publish] = self.summaries(is_final);
        LoopStatsSample {
            stamp,
            kind: self.kind as u32,
            instance: self.instance,
            is_final: u32::from(is_final),
            reserved: 0,
            period_ns: self.period_ns,
            deadline_ns: self.deadline_ns,
            cycles: self.cycles,
            deadline_misses: self.misses,
            skipped_releases: self.skipped,
            jitter,
            execution,
            input_age,
            worst_cycle: self.worst.0,
            worst_cycle_sim_time: self.worst.1,
            worst_cycle_ns: self.worst.2,
            solves: self.solves,
            solve_failures: self.solve_failures,
            iterations_max: self.iterations_max,
            latency,
            ipc: self.ipc,
            steady_state_allocations: self
                .allocations_at_steady_state
                .map_or(u64::MAX, |base| self.allocations_now.heap - base.heap),
            steady_state_pool_blocks: self
                .allocations_at_steady_state
                .map_or(u64::MAX, |base| self.allocations_now.pool - base.pool),
            pool_high_water_blocks: self.allocations_now.pool_high_water,
            late_inputs: self.late_inputs,
            failsafe_entries: self.failsafe.0,
            failsafe_cycles: self.failsafe.1,
            failsafe_entered: self.failsafe.2,
            failsafe_left: self.failsafe.3,
            execution_buckets: self.execution_buckets,
            wake,
            poll,
            polling_ns: self.polling_ns,
            publish,
        }
    }
}

/// Folds the last statistics of one incarnation of a loop (`s`, the newer) into those of its
/// earlier incarnations (`into`), so that a process restarted for days is one row, not one per
/// restart. Counts add up (cycles, misses, skipped releases, solves, late inputs, fail-safe
/// entries and cycles, traffic, polling, the execution histogram); the steady-state heap calls
/// add up unless either was not counted; each percentile becomes the worst of the two (no
/// incarnation's was worse; the folded row's p50 is not the p50 of all their cycles), the
/// smallest the smaller; the worst cycle is the longer one's; the stamp and the latest fail-safe
/// spell are the newer's.
pub fn fold_incarnation(into: &mut LoopStatsSample, s: &LoopStatsSample) {
    fn worst(a: PercentilesNs, b: PercentilesNs) -> PercentilesNs {
        // An empty set of percentiles (no such event in that incarnation) is all zero.
        let empty = |p: &PercentilesNs| p.max == 0;
        match (empty(&a), empty(&b)) {
            (true, _) => b,
            (_, true) => a,
            _ => PercentilesNs {
                min: a.min.min(b.min),
                p50: a.p50.max(b.p50),
                p90: a.p90.max(b.p90),
                p99: a.p99.max(b.p99),
                p999: a.p999.max(b.p999),
                max: a.max.max(b.max),
            },
        }
    }
    let counted = |a: u64, b: u64| {
        if a == u64::MAX || b == u64::MAX {
            u64::MAX
        } else {
            a + b
        }
    };
    into.stamp = s.stamp;
    into.is_final = 0;
    into.cycles += s.cycles;
    into.deadline_misses += s.deadline_misses;
    into.skipped_releases += s.skipped_releases;
    into.jitter = worst(into.jitter, s.jitter);
    into.execution = worst(into.execution, s.execution);
    into.input_age = worst(into.input_age, s.input_age);
    if s.worst_cycle_ns > into.worst_cycle_ns {
        into.worst_cycle = s.worst_cycle;
        into.worst_cycle_sim_time = s.worst_cycle_sim_time;
        into.worst_cycle_ns = s.worst_cycle_ns;
    }
    into.solves += s.solves;
    into.solve_failures += s.solve_failures;
    into.iterations_max = into.iterations_max.max(s.iterations_max);
    into.latency = worst(into.latency, s.latency);
    for (a, b) in into.ipc.iter_mut().zip(s.ipc.iter()) {
        *a = a.plus(b);
    }
    into.steady_state_allocations =
        counted(into.steady_state_allocations, s.steady_state_allocations);
    into.steady_state_pool_blocks =
        counted(into.steady_state_pool_blocks, s.steady_state_pool_blocks);
    into.pool_high_water_blocks = into.pool_high_water_blocks.max(s.pool_high_water_blocks);
    into.late_inputs += s.late_inputs;
    into.failsafe_entries += s.failsafe_entries;
    into.failsafe_cycles += s.failsafe_cycles;
    into.failsafe_entered = s.failsafe_entered;
    into.failsafe_left = s.failsafe_left;
    for (a, b) in into
        .execution_buckets
        .counts
        .iter_mut()
        .zip(s.execution_buckets.counts.iter())
    {
        *a += b;
    }
    into.wake = worst(into.wake, s.wake);
    into.poll = worst(into.poll, s.poll);
    into.polling_ns += s.polling_ns;
    into.publish = worst(into.publish, s.publish);
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn misses_jitter_execution_and_the_worst_cycle_are_counted() {
        let mut a = LoopAccount::new(LoopKind::Autopilot, 2, 5 * MS, 5 * MS);
        for k in 0..100u64 {
            let release = MonoTime::from_nanos(k * 5 * MS);
            // Every cycle starts 10 us late and runs 1 ms, but cycle 42 runs 6 ms (a miss).
            let exec = if k == 42 { 6 * MS } else { MS };
            a.record(&CycleTimes {
                release,
                start: release.plus(10_000),
                finish: release.plus(10_000 + exec),
                sim_time: SimTime::from_nanos(k * 5 * MS),
                input_age_ns: Some(20_000),
            });
        }
        a.skipped(1);
        a.record_solves(3, 1, 17);
        let s = a.sample(Stamp::default(), true);
        assert_eq!(
            (s.cycles, s.deadline_misses, s.skipped_releases),
            (100, 1, 1)
        );
        assert_eq!((s.kind, s.instance, s.is_final), (1, 2, 1));
        // 3 significant digits.
        let near = |v: u64, want: u64| (v as f64 - want as f64).abs() <= want as f64 * 1e-3;
        assert!(near(s.jitter.p50, 10_000) && near(s.jitter.max, 10_000));
        assert!(near(s.execution.p50, MS) && near(s.execution.max, 6 * MS));
        assert!(near(s.input_age.p99, 20_000));
        assert_eq!(
            (s.worst_cycle, s.worst_cycle_sim_time, s.worst_cycle_ns),
            (42, SimTime::from_nanos(210 * MS), 6 * MS)
        );
        assert_eq!((s.solves, s.solve_failures, s.iterations_max), (3, 1, 17));
        assert_eq!(s.validate(), Ok(()));
    }

    #[test]
    fn folded_incarnations_add_their_counts_and_keep_the_worst_percentiles() {
        // Two incarnations of one autopilot: 100 cycles of 1 ms with one 6 ms miss, then 50
        // cycles of 2 ms with none.
        let run = |cycles: u64, exec: u64, slow: Option<u64>| {
            let mut a = LoopAccount::new(LoopKind::Autopilot, 0, 5 * MS, 5 * MS);
            for k in 0..cycles {
                let release = MonoTime::from_nanos(k * 5 * MS);
                let e = if slow == Some(k) { 6 * MS } else { exec };
                a.record(&CycleTimes {
                    release,
                    start: release,
                    finish: release.plus(e),
                    sim_time: SimTime::from_nanos(k * 5 * MS),
                    input_age_ns: None,
                });
            }
            let mut s = a.sample(Stamp::default(), true);
            s.ipc[0].published = cycles;
            s.steady_state_allocations = 0;
            s
        };
        let first = run(100, MS, Some(42));
        let second = run(50, 2 * MS, None);
        let mut folded = first;
        fold_incarnation(&mut folded, &second);
        assert_eq!(
            (
                folded.cycles,
                folded.deadline_misses,
                folded.ipc[0].published
            ),
            (150, 1, 150)
        );
        assert_eq!(folded.is_final, 0);
        let near = |v: u64, want: u64| (v as f64 - want as f64).abs() <= want as f64 * 1e-3;
        // The worst of each: the second's median, the first's maximum and worst cycle.
        assert!(near(folded.execution.p50, 2 * MS) && near(folded.execution.max, 6 * MS));
        assert!(near(folded.execution.min, MS));
        assert_eq!((folded.worst_cycle, folded.worst_cycle_ns), (42, 6 * MS));
        let cycles: u64 = folded.execution_buckets.counts.iter().sum();
        assert_eq!(cycles, 150);
        // A count one incarnation could not make stays "not counted".
        let mut uncounted = second;
        uncounted.steady_state_allocations = u64::MAX;
        fold_incarnation(&mut folded, &uncounted);
        assert_eq!(folded.steady_state_allocations, u64::MAX);
    }

    #[test]
    fn wake_ups_and_polling_are_counted_with_their_total() {
        let mut a = LoopAccount::new(LoopKind::Autopilot, 0, 5 * MS, MS);
        // 99 wake-ups 60 us late polling 40 us each, one 700 us late that did not poll, and a
        // cycle that did not sleep but polled 2 us.
        for _ in 0..99 {
            a.record_wait(Some(60_000), 40_000);
        }
        a.record_wait(Some(700_000), 0);
        a.record_wait(None, 2_000);
        let s = a.sample(Stamp::default(), true);
        let near = |v: u64, want: u64| (v as f64 - want as f64).abs() <= want as f64 * 1e-3;
        assert!(
            near(s.wake.p50, 60_000) && near(s.wake.max, 700_000),
            "{:?}",
            s.wake
        );
        assert!(
            near(s.poll.min, 2_000) && near(s.poll.p50, 40_000),
            "{:?}",
            s.poll
        );
        assert_eq!(s.polling_ns, 99 * 40_000 + 2_000);
        assert_eq!(s.publish, PercentilesNs::default(), "nothing published yet");
    }

    #[test]
    fn publish_times_are_summarised() {
        let mut a = LoopAccount::new(LoopKind::Sim, 0, 5 * MS, 5 * MS);
        for k in 0..100 {
            a.record_publish(if k == 99 { 50_000 } else { 3_000 });
        }
        let s = a.sample(Stamp::default(), true);
        let near = |v: u64, want: u64| (v as f64 - want as f64).abs() <= want as f64 * 1e-3;
        assert!(near(s.publish.p50, 3_000), "{:?}", s.publish);
        assert!(near(s.publish.max, 50_000), "{:?}", s.publish);
    }

    #[test]
    fn heartbeats_carry_current_counters_and_percentiles_at_most_a_second_old() {
        let mut a = LoopAccount::new(LoopKind::Sim, 0, 5 * MS, 5 * MS);
        let cycle = |a: &mut LoopAccount, k: u64, exec: u64| {
            let release = MonoTime::from_nanos(k * 5 * MS);
            a.record(&CycleTimes {
                release,
                start: release,
                finish: release.plus(exec),
                sim_time: SimTime::from_nanos(k * 5 * MS),
                input_age_ns: None,
            })
        };
        let near = |v: u64, want: u64| (v as f64 - want as f64).abs() <= want as f64 * 1e-3;
        cycle(&mut a, 0, MS);
        assert!(near(a.sample(Stamp::default(), false).execution.max, MS));
        // 100 cycles (half a second) later: the counters move, the percentiles wait.
        for k in 1..=100 {
            cycle(&mut a, k, 2 * MS);
        }
        let s = a.sample(Stamp::default(), false);
        assert_eq!(s.cycles, 101);
        assert!(near(s.execution.max, MS));
        // The final sample is always current; so is one a second after the last refresh.
        assert!(near(a.sample(Stamp::default(), true).execution.max, 2 * MS));
        for k in 101..=400 {
            cycle(&mut a, k, 3 * MS);
        }
        assert!(near(
            a.sample(Stamp::default(), false).execution.max,
            3 * MS
        ));
    }
}
