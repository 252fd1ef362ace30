//! What one aircraft receives over its links: for each other aircraft, the link from it, the
//! samples on their way and what the link did.

use crate::{Arrival, DelayLine, Fate, Link, LinkCount, LinkTable};

/// One sender's link into this receiver.
#[derive(Debug, Clone)]
struct FromOne<T> {
    link: Link,
    line: DelayLine<T>,
    count: LinkCount,
    /// The newest sequence number offered, to count the ones the transport lost.
    newest_offered: Option<u64>,
}

/// What aircraft `to` receives from every other aircraft of a run: each sample offered is
/// judged by its link ([`Link::judge`]), held until due if delivered, and counted.
///
/// Times are whole units of the receiver's clock: ticks in lockstep and in process, nanoseconds
/// in realtime; a delay is rounded up to the next unit.
///
/// ```
/// use links::{Inbound, LinkParams, LinkTable};
/// let table = LinkTable {
///     seed: 1,
///     default: LinkParams::new(0.012, 0.0, 0.0, None, None)?,
///     overrides: vec![],
/// };
/// // Aircraft 1 of 3 receives; one tick is 5 ms.
/// let mut inbound = Inbound::new(&table, 3, 1);
/// inbound.offer(0, 10, 50.0, 100, 0.005, &"plan 10 of aircraft 0");
/// assert!(inbound.take_due(0, 102).is_none()); // 12 ms is 3 ticks
/// assert_eq!(*inbound.take_due(0, 103).unwrap().value, "plan 10 of aircraft 0");
/// assert_eq!(inbound.count(0).delivered, 1);
/// # Ok::<(), links::LinkError>(())
/// ```
#[derive(Debug, Clone)]
pub struct Inbound<T> {
    to: u32,
    from: Vec<Option<FromOne<T>>>,
}

impl<T: Clone> Inbound<T> {
    /// What aircraft `to` of `aircraft` receives over the links of `table`.
    pub fn new(table: &LinkTable, aircraft: usize, to: u32) -> Self {
        Self {
            to,
            from: (0..aircraft as u32)
                .map(|j| {
                    (j != to).then(|| FromOne {
                        link: table.link(j, to),
                        line: DelayLine::default(),
                        count: LinkCount::default(),
                        newest_offered: None,
                    })
                })
                .collect(),
        }
    }

    /// The receiver.
    pub fn to(&self) -> u32 {
        self.to
    }

    /// Sample `seq` of aircraft `from`, sent at `sent_at` when the two were `distance_m` apart:
    /// judged, and held until it is due if the model delivers it. `unit_s` is the length of
    /// one unit of the receiver's clock (s). Returns its fate; `None` (nothing held or counted)
    /// for a sender that is not another aircraft of the run, or a sample not newer than the
    /// newest offered from it (a repeat).
    pub fn offer(
        &mut self,
        from: u32,
        seq: u64,
        distance_m: f64,
        sent_at: u64,
        unit_s: f64,
        value: &T,
    ) -> Option<Fate> {
        let one = self.from.get_mut(from as usize)?.as_mut()?;
        if let Some(newest) = one.newest_offered {
            if seq <= newest {
                // Offered before (a receiver that reads the newest sample again), or older
                // than one offered: it could never be used.
                return None;
            }
            // Samples between the newest offered and this one never reached the receiver: the
            // transport lost them before the model could judge them.
            one.count.lost += seq - newest - 1;
        }
        one.newest_offered = Some(seq);
        let fate = one.link.judge(seq, distance_m);
        one.count.count(&fate);
        if let Some(delay) = fate.delay_ticks(unit_s) {
            one.line.send(sent_at.saturating_add(delay), seq, value);
        }
        Some(fate)
    }

    /// The newest sample of `from` due by `now` that is newer than every one used before.
    pub fn take_due(&mut self, from: u32, now: u64) -> Option<Arrival<'_, T>> {
        self.from
            .get_mut(from as usize)?
            .as_mut()?
            .line
            .take_due(now)
    }

    /// What the link from `from` did so far (zero for the receiver itself).
    pub fn count(&self, from: u32) -> LinkCount {
        self.from
            .get(from as usize)
            .and_then(Option::as_ref)
            .map_or_else(LinkCount::default, |o| LinkCount {
                superseded: o.line.superseded(),
                ..o.count
            })
    }
}
