//! What a receiver holds of one link: the samples on their way, each until it is due.

/// One sample that came due.
#[derive(Debug, PartialEq)]
pub struct Arrival<'a, T> {
    /// Its sequence number.
    pub seq: u64,
    /// The sample.
    pub value: &'a T,
}

#[derive(Debug, Clone)]
struct InFlight<T> {
    due: u64,
    seq: u64,
    value: T,
}

/// The samples of one link that were delivered by the model but are not due yet, each held
/// until its due time (ticks in lockstep and in process, nanoseconds of the receiver's clock in
/// realtime): the receiver uses the newest that is due, and never an older one after it.
///
/// Storage is kept: once the line has held as many samples at once as the link's delay spans,
/// [`DelayLine::send`] copies into a slot already there (`Clone::clone_from`) and makes no heap
/// call.
///
/// ```
/// use links::DelayLine;
/// let mut line = DelayLine::default();
/// line.send(30, 1, &"first");
/// line.send(25, 2, &"second, faster");
/// assert_eq!(line.take_due(20), None);
/// let a = line.take_due(26).unwrap();
/// assert_eq!((a.seq, *a.value), (2, "second, faster"));
/// // The first arrives after the second was used: it is superseded, never used.
/// assert_eq!(line.take_due(40), None);
/// assert_eq!(line.superseded(), 1);
/// ```
#[derive(Debug, Clone)]
pub struct DelayLine<T> {
    /// Slots `..busy` hold samples on their way; the rest are storage to reuse.
    slots: Vec<InFlight<T>>,
    busy: usize,
    /// The sequence number of the newest sample used.
    newest_used: Option<u64>,
    superseded: u64,
    /// The slot of the sample [`DelayLine::take_due`] returned.
    taken: Option<usize>,
}

impl<T> Default for DelayLine<T> {
    fn default() -> Self {
        Self {
            slots: Vec::new(),
            busy: 0,
            newest_used: None,
            superseded: 0,
            taken: None,
        }
    }
}

impl<T: Clone> DelayLine<T> {
    /// Holds `value`, of sequence number `seq`, until `due`.
    pub fn send(&mut self, due: u64, seq: u64, value: &T) {
        self.release_taken();
        if self.busy < self.slots.len() {
            let slot = &mut self.slots[self.busy];
            slot.due = due;
            slot.seq = seq;
            slot.value.clone_from(value);
        } else {
            self.slots.push(InFlight {
                due,
                seq,
                value: value.clone(),
            });
        }
        self.busy += 1;
    }

    /// The newest sample due by `now` and newer than every sample used before, if any; every
    /// other sample due by then is let go (counted in [`DelayLine::superseded`]).
    pub fn take_due(&mut self, now: u64) -> Option<Arrival<'_, T>> {
        self.release_taken();
        let best_seq = self.slots[..self.busy]
            .iter()
            .filter(|f| f.due <= now && self.newest_used.is_none_or(|u| f.seq > u))
            .map(|f| f.seq)
            .max();
        // Every other sample due by now is let go; the best one stays.
        let mut best = None;
        let mut k = 0;
        while k < self.busy {
            let f = &self.slots[k];
            if f.due > now {
                k += 1;
            } else if best.is_none() && Some(f.seq) == best_seq {
                best = Some(k);
                k += 1;
            } else {
                self.superseded += 1;
                self.retire(k);
            }
        }
        let b = best?;
        self.newest_used = Some(self.slots[b].seq);
        self.taken = Some(b);
        Some(Arrival {
            seq: self.slots[b].seq,
            value: &self.slots[b].value,
        })
    }

    /// Samples that came due after a newer one had been used, or together with a newer one.
    pub fn superseded(&self) -> u64 {
        self.superseded
    }

    /// Samples on their way.
    pub fn in_flight(&self) -> usize {
        self.busy - usize::from(self.taken.is_some())
    }

    /// Slots allocated (on their way, taken, or free to reuse).
    pub fn slots_len(&self) -> usize {
        self.slots.len()
    }

    /// Moves busy slot `k` out of the busy range (swapping the last busy one into its place).
    fn retire(&mut self, k: usize) {
        self.busy -= 1;
        self.slots.swap(k, self.busy);
    }

    fn release_taken(&mut self) {
        if let Some(b) = self.taken.take() {
            self.retire(b);
        }
    }
}
