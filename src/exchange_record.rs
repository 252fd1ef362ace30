//! What the decentralized MPCs knew of each other in a run: per link (with a link model) what
//! it did with the plans sent over it, the age of the plans used and the spells it was down;
//! per aircraft the neighbours its QP held over time. Pure: the executors feed it.

use hdrhistogram::Histogram;
use links::{Fate, LinkCount};
use mpc::NeighbourUse;

/// A link counts as down over a spell of at least this many plans in a row dropped by the
/// model: 0.3 s at 10 Hz, longer than a loss or two of an otherwise working link.
pub const DOWN_SPELL_MIN: u64 = 3;

/// One directed link's record.
#[derive(Debug, Clone)]
pub struct LinkRecord {
    /// The sender.
    pub from: usize,
    /// The receiver.
    pub to: usize,
    /// What the link did.
    pub count: LinkCount,
    /// The age of the sender's plan each time the receiver's QP held it (us).
    pub age_us: Histogram<u64>,
    /// Spells of at least [`DOWN_SPELL_MIN`] plans dropped in a row: the send times of the
    /// first dropped and of the next delivered (or the run's end) (s).
    pub down_s: Vec<(f64, f64)>,
    /// The current run of drops: its first send time and length.
    dropping: Option<(f64, u64)>,
}

/// The neighbours one aircraft's QP held, each time they changed.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct NeighbourTrack {
    /// (time of the cycle, the aircraft held, ascending), from the first cycle on, one entry
    /// per change.
    pub changes: Vec<(f64, Vec<usize>)>,
    /// Fewest held in a cycle.
    pub min: usize,
    /// Most held in a cycle.
    pub max: usize,
    /// Sum over cycles (for the mean).
    pub sum: u64,
    /// Cycles counted.
    pub cycles: u64,
}

/// The run's record of what the MPCs knew of each other.
#[derive(Debug, Clone)]
pub struct ExchangeRecord {
    /// Every directed link, sender-major (empty without a link model).
    pub links: Vec<LinkRecord>,
    /// One per aircraft.
    pub neighbours: Vec<NeighbourTrack>,
    n: usize,
    held: Vec<usize>,
}

impl ExchangeRecord {
    /// The record of a run of `n` aircraft, with links to record if `links`.
    pub fn new(n: usize, links: bool) -> Self {
        let links = if links {
            (0..n)
                .flat_map(|from| {
                    (0..n)
                        .filter(move |&to| to != from)
                        .map(move |to| (from, to))
                })
                .map(|(from, to)| LinkRecord {
                    from,
                    to,
                    count: LinkCount::default(),
                    age_us: Histogram::new_with_bounds(1, 3_600_000_000, 3)
                        .expect("static histogram bounds are valid"),
                    down_s: Vec::new(),
                    dropping: None,
                })
                .collect()
        } else {
            Vec::new()
        };
        Self {
            links,
            neighbours: vec![NeighbourTrack::default(); n],
            n,
            held: Vec::new(),
        }
    }

    fn link_mut(&mut self, from: usize, to: usize) -> Option<&mut LinkRecord> {
        if self.links.is_empty() || from == to || from >= self.n || to >= self.n {
            return None;
        }
        let k = from * (self.n - 1) + if to > from { to - 1 } else { to };
        self.links.get_mut(k)
    }

    /// A plan sent from `from` to `to` at `time_s` met `fate`.
    pub fn note_fate(&mut self, from: usize, to: usize, time_s: f64, fate: &Fate) {
        let Some(link) = self.link_mut(from, to) else {
            return;
        };
        match fate {
            Fate::Dropped(_) => {
                let run = link.dropping.get_or_insert((time_s, 0));
                run.1 += 1;
            }
            Fate::Delivered { .. } => link.end_spell(time_s),
        }
    }

    /// One MPC cycle at `time_s` held `uses` (every QP's neighbours, by aircraft).
    pub fn note_cycle(&mut self, time_s: f64, planning: &[usize], uses: &[NeighbourUse]) {
        for &i in planning {
            self.held.clear();
            self.held
                .extend(uses.iter().filter(|u| u.aircraft == i).map(|u| u.neighbour));
            let Some(track) = self.neighbours.get_mut(i) else {
                continue;
            };
            let k = self.held.len();
            if track.cycles == 0 {
                (track.min, track.max) = (k, k);
            }
            track.min = track.min.min(k);
            track.max = track.max.max(k);
            track.sum += k as u64;
            track.cycles += 1;
            if track.changes.last().is_none_or(|(_, h)| *h != self.held) {
                track.changes.push((time_s, self.held.clone()));
            }
        }
        for u in uses {
            if let (Some(age_s), Some(link)) = (u.age_s, self.link_mut(u.neighbour, u.aircraft)) {
                let _ = link.age_us.record(((age_s * 1e6).round() as u64).max(1));
            }
        }
    }

    /// The run ended at `time_s` with the links' counts `count(from, to)`.
    pub fn finish(&mut self, time_s: f64, count: impl Fn(usize, usize) -> Option<LinkCount>) {
        for link in &mut self.links {
            link.end_spell(time_s);
            if let Some(c) = count(link.from, link.to) {
                link.count = c;
            }
        }
    }

    /// Every spell a link was down, over all links, merged where they overlap (s).
    pub fn down_spells(&self) -> Vec<(f64, f64)> {
        let mut all: Vec<(f64, f64)> = self.links.iter().flat_map(|l| l.down_s.clone()).collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut merged: Vec<(f64, f64)> = Vec::new();
        for (a, b) in all {
            match merged.last_mut() {
                Some(last) if a <= last.1 => last.1 = last.1.max(b),
                _ => merged.push((a, b)),
            }
        }
        merged
    }
}

impl LinkRecord {
    fn end_spell(&mut self, time_s: f64) {
        if let Some((start, len)) = self.dropping.take()
            && len >= DOWN_SPELL_MIN
        {
            self.down_s.push((start, time_s));
        }
    }
}
