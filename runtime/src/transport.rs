//! The transport boundary: the one interface a process loop talks to the other processes
//! through. [`Publish`] and [`Receive`] are what the executor and the nodes' adapters need of a
//! channel (publish a sample; take the next, the newest, or sleep until one comes; count what
//! went through); [`Transport`] opens them by typed [`Topic`]. The iceoryx2 ports of
//! [`crate::ipc`] implement them today; a transport between hosts implements the same traits,
//! and neither the nodes nor the schedule change.
//!
//! What a subscriber accepts is not the transport's to decide: [`Receipts`] holds the checks
//! every received sample passes (finite, its topic's aircraft, sequence moving forward within
//! its publisher's epoch), whatever carried it.

use shared::samples::IpcCounts;
use shared::time::MonoTime;
use shared::topic::{Sample, Topic};
use std::time::Duration;
use thiserror::Error;

/// Why an operation of a transport failed.
#[derive(Debug, Error)]
pub enum TransportError {
    /// The namespace cannot name the run's services and files.
    #[error(
        "namespace '{0}' is not usable: 1 to 64 characters of letters, digits, '-' and '_' only"
    )]
    BadNamespace(String),
    /// The transport refused the node, a service or a port, or an operation on one.
    #[error("{what}")]
    Port {
        /// What was being done.
        what: String,
        /// The transport's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
}

/// What a subscriber saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counts {
    /// Samples that passed the checks.
    pub received: u64,
    /// Samples dropped: not finite, another aircraft than the topic's or the run's, from a dead
    /// incarnation of the publisher, or with a sequence number not after the
    /// previous one.
    pub dropped_invalid: u64,
    /// Sequence numbers skipped between two accepted samples: samples lost on the way (overwritten
    /// in a full queue, or never sent).
    pub lost: u64,
    /// Times the publisher came back with a new epoch (a restarted process).
    pub publisher_restarts: u64,
}

/// The sending end of a channel of one topic.
pub trait Publish<T: Sample> {
    /// Publishes `sample`, its stamp's epoch set to the publisher's.
    fn publish(&mut self, sample: T) -> Result<(), TransportError>;
    /// Samples published so far.
    fn published(&self) -> u64;
    /// The topic.
    fn topic(&self) -> Topic<T>;
    /// Touches the send path without sending anything (for shared memory: a loan given back
    /// unsent), so that the next publish does not start cold; see [`crate::poll`].
    fn warm(&mut self);
}

/// The receiving end of a channel of one topic: every sample handed on has passed
/// [`Receipts`].
pub trait Receive<T: Sample> {
    /// The next valid sample in arrival order, or `None` when nothing is queued.
    fn take(&mut self) -> Result<Option<T>, TransportError>;
    /// Sleeps until a sample may have arrived or `timeout` passes; true if woken by one.
    fn wait(&mut self, timeout: Duration) -> Result<bool, TransportError>;
    /// Whether a sample is queued, without taking it (nor checking it: [`Self::take`] may still
    /// drop it as invalid).
    fn queued(&self) -> Result<bool, TransportError>;
    /// What this end has seen.
    fn counts(&self) -> Counts;
    /// The topic.
    fn topic(&self) -> Topic<T>;

    /// The first queued valid sample `wanted` accepts, taking (and dropping) the ones before
    /// it; `None` when the queue ran out first.
    fn take_wanted(
        &mut self,
        wanted: &mut impl FnMut(&T) -> bool,
    ) -> Result<Option<T>, TransportError> {
        while let Some(s) = self.take()? {
            if wanted(&s) {
                return Ok(Some(s));
            }
        }
        Ok(None)
    }

    /// The newest valid sample, dropping (and counting as received) the older ones queued
    /// before it; `None` when nothing new has arrived.
    fn latest(&mut self) -> Result<Option<T>, TransportError> {
        let mut newest = None;
        while let Some(v) = self.take()? {
            newest = Some(v);
        }
        Ok(newest)
    }
}

/// A way of opening channels by topic: the connection of one process to a run.
pub trait Transport {
    /// Its sending end.
    type Publisher<T: Sample>: Publish<T>;
    /// Its receiving end.
    type Subscriber<T: Sample>: Receive<T>;
    /// A publisher of `topic`; with `wake`, each publish wakes the subscribers sleeping in
    /// [`Receive::wait`].
    fn publisher<T: Sample>(
        &self,
        topic: Topic<T>,
        wake: bool,
    ) -> Result<Self::Publisher<T>, TransportError>;
    /// A subscriber of `topic`; with `wake` it can sleep until a sample comes, without it
    /// [`Receive::wait`] polls.
    fn subscriber<T: Sample>(
        &self,
        topic: Topic<T>,
        wake: bool,
    ) -> Result<Self::Subscriber<T>, TransportError>;
}

/// The checks every received sample passes, and the counts they keep.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Receipts {
    topic_vehicle: Option<u32>,
    vehicle_count: usize,
    /// The (epoch, sequence number) of the last accepted sample.
    last: Option<(MonoTime, u64)>,
    counts: Counts,
}

impl Receipts {
    /// The checks for a subscriber of `topic` in a run of `vehicle_count` aircraft.
    pub fn new<T: Sample>(topic: Topic<T>, vehicle_count: usize) -> Self {
        Self {
            topic_vehicle: topic.vehicle(),
            vehicle_count,
            last: None,
            counts: Counts::default(),
        }
    }

    /// `value` if it passes, counted; `None` (counted as dropped) if not: not finite, another
    /// aircraft than the topic's or the run's, from a dead incarnation of its publisher, or a
    /// sequence number not after the previous one. Gaps in the sequence count as lost.
    pub fn accept<T: Sample>(&mut self, value: T) -> Option<T> {
        let wrong_aircraft = matches!(
            (self.topic_vehicle, value.vehicle()),
            (Some(t), Some(v)) if t != v
        );
        if wrong_aircraft || value.validate(self.vehicle_count).is_err() {
            self.counts.dropped_invalid += 1;
            return None;
        }
        let (epoch, seq) = (value.stamp().epoch, value.stamp().seq);
        match self.last {
            // A dead incarnation's sample, or a sequence number not moving forward.
            Some((last_epoch, last_seq))
                if epoch < last_epoch || (epoch == last_epoch && seq <= last_seq) =>
            {
                self.counts.dropped_invalid += 1;
                return None;
            }
            Some((last_epoch, last_seq)) if epoch == last_epoch => {
                self.counts.lost += seq - last_seq - 1;
            }
            // A restarted publisher: its sequence starts afresh (what it did not send while it
            // was down is not counted as lost here; the launcher accounts for its outage).
            Some(_) => self.counts.publisher_restarts += 1,
            None => {}
        }
        self.last = Some((epoch, seq));
        self.counts.received += 1;
        Some(value)
    }

    /// What passed and what did not.
    pub fn counts(&self) -> Counts {
        self.counts
    }
}

/// What a set of publishers of one sample kind sent.
pub fn sent<'a, T: Sample, P: Publish<T> + 'a>(
    publishers: impl IntoIterator<Item = &'a P>,
) -> IpcCounts {
    IpcCounts {
        published: publishers.into_iter().map(|o| o.published()).sum(),
        ..IpcCounts::default()
    }
}

/// What a set of subscribers of one sample kind received, dropped and lost.
pub fn received<'a, T: Sample, R: Receive<T> + 'a>(
    subscribers: impl IntoIterator<Item = &'a R>,
) -> IpcCounts {
    let mut c = IpcCounts::default();
    for i in subscribers {
        let k = i.counts();
        c.received += k.received;
        c.dropped_invalid += k.dropped_invalid;
        c.lost += k.lost;
    }
    c
}
