//! The link model between aircraft: what happens to a sample one aircraft sends another over
//! their radio link. It owns the model's validated parameters ([`LinkParams`], [`Burst`]), a
//! directed link's state ([`Link`]) and the fate of each sample ([`Fate`]): delivered after a
//! latency plus jitter, or dropped by independent loss, by a Gilbert-Elliott burst, or because
//! the receiver is out of range.
//!
//! Pure and deterministic: no clock, no IO. Every draw comes from a generator seeded by the
//! run's seed, the link (sender, receiver) and the sample's sequence number, so a sample's fate
//! does not depend on which other samples were judged, in which order, or in which process: the
//! in-process run, a lockstep receiver and a realtime receiver on another host decide alike.
//! The burst state is a Markov chain over sequence numbers whose every step is such a draw,
//! restarted at every [`CHAIN_BLOCK`]-th one, so a receiver that misses samples (lost by the
//! transport) or starts late still finds the same chain.
//!
//! ```
//! use links::{Burst, Fate, Link, LinkParams};
//! let params = LinkParams::new(0.100, 0.020, 0.05, Some(Burst::new(0.01, 0.3, 0.0, 0.8)?), Some(400.0))?;
//! let mut link = Link::new(params, 7, 0, 1);
//! match link.judge(1, 120.0) {
//!     Fate::Delivered { delay_s } => assert!((0.100..0.120).contains(&delay_s)),
//!     Fate::Dropped(cause) => println!("dropped: {cause:?}"),
//! }
//! // Out of range, nothing arrives.
//! assert_eq!(link.judge(2, 500.0), Fate::Dropped(links::DropCause::OutOfRange));
//! # Ok::<(), links::LinkError>(())
//! ```

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::Serialize;
use thiserror::Error;

mod delay_line;
mod inbound;
mod table;
pub use delay_line::{Arrival, DelayLine};
pub use inbound::Inbound;
pub use table::{LinkCount, LinkOverride, LinkTable};

/// A parameter of the link model out of its range.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum LinkError {
    /// A parameter is not finite or outside its allowed range.
    #[error("{name} = {value}: must be {allowed}")]
    OutOfRange {
        /// The parameter's name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What is allowed.
        allowed: &'static str,
    },
}

fn check(
    name: &'static str,
    value: f64,
    ok: impl Fn(f64) -> bool,
    allowed: &'static str,
) -> Result<f64, LinkError> {
    if value.is_finite() && ok(value) {
        Ok(value)
    } else {
        Err(LinkError::OutOfRange {
            name,
            value,
            allowed,
        })
    }
}

fn probability(name: &'static str, value: f64) -> Result<f64, LinkError> {
    check(name, value, |v| (0.0..=1.0).contains(&v), "in [0, 1]")
}

/// Gilbert-Elliott burst loss: a two-state Markov chain (good, bad) stepped once per sample,
/// each state with its own loss probability.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Burst {
    p_good_to_bad: f64,
    p_bad_to_good: f64,
    loss_good: f64,
    loss_bad: f64,
}

impl Burst {
    /// A chain that goes bad with probability `p_good_to_bad` per sample and recovers with
    /// `p_bad_to_good` (a bad spell lasts 1 / `p_bad_to_good` samples on average), losing a
    /// sample with `loss_good` in the good state and `loss_bad` in the bad one. Every
    /// probability is in [0, 1]; `p_bad_to_good` is above 0, or a bad spell would never end.
    pub fn new(
        p_good_to_bad: f64,
        p_bad_to_good: f64,
        loss_good: f64,
        loss_bad: f64,
    ) -> Result<Self, LinkError> {
        Ok(Self {
            p_good_to_bad: probability("burst.p_good_to_bad", p_good_to_bad)?,
            p_bad_to_good: check(
                "burst.p_bad_to_good",
                p_bad_to_good,
                |v| v > 0.0 && v <= 1.0,
                "in (0, 1]",
            )?,
            loss_good: probability("burst.loss_good", loss_good)?,
            loss_bad: probability("burst.loss_bad", loss_bad)?,
        })
    }

    /// The share of samples the chain loses in the long run: the stationary probability of each
    /// state times its loss.
    pub fn stationary_loss(&self) -> f64 {
        let bad = self.stationary_bad();
        (1.0 - bad) * self.loss_good + bad * self.loss_bad
    }

    /// The long-run probability of the bad state.
    pub fn stationary_bad(&self) -> f64 {
        self.p_good_to_bad / (self.p_good_to_bad + self.p_bad_to_good)
    }

    /// The mean length of a bad spell, in samples.
    pub fn mean_bad_spell(&self) -> f64 {
        1.0 / self.p_bad_to_good
    }
}

/// One directed link's parameters, validated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LinkParams {
    latency_s: f64,
    jitter_s: f64,
    loss: f64,
    burst: Option<Burst>,
    range_m: Option<f64>,
}

impl LinkParams {
    /// A link that delays every sample by `latency_s` plus a uniform draw in [0, `jitter_s`),
    /// loses each with probability `loss` independently, and on top of it by the `burst` chain,
    /// and delivers nothing to a receiver farther than `range_m` (no limit with `None`).
    /// Latency and jitter are >= 0 s, `loss` in [0, 1], the range > 0 m.
    pub fn new(
        latency_s: f64,
        jitter_s: f64,
        loss: f64,
        burst: Option<Burst>,
        range_m: Option<f64>,
    ) -> Result<Self, LinkError> {
        Ok(Self {
            latency_s: check("latency_s", latency_s, |v| v >= 0.0, ">= 0")?,
            jitter_s: check("jitter_s", jitter_s, |v| v >= 0.0, ">= 0")?,
            loss: probability("loss", loss)?,
            burst,
            range_m: range_m
                .map(|r| check("range_m", r, |v| v > 0.0, "> 0"))
                .transpose()?,
        })
    }

    /// A perfect link: no delay, no loss, no range.
    pub const PERFECT: Self = Self {
        latency_s: 0.0,
        jitter_s: 0.0,
        loss: 0.0,
        burst: None,
        range_m: None,
    };

    /// The latency (s).
    pub fn latency_s(&self) -> f64 {
        self.latency_s
    }

    /// The jitter's width (s).
    pub fn jitter_s(&self) -> f64 {
        self.jitter_s
    }

    /// The independent loss probability.
    pub fn loss(&self) -> f64 {
        self.loss
    }

    /// The burst chain, if any.
    pub fn burst(&self) -> Option<&Burst> {
        self.burst.as_ref()
    }

    /// The communication range (m), if any.
    pub fn range_m(&self) -> Option<f64> {
        self.range_m
    }
}

/// Why the model dropped a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DropCause {
    /// Independent loss.
    Loss,
    /// Lost in the burst chain's current state.
    Burst,
    /// The receiver was farther than the link's range.
    OutOfRange,
}

/// What becomes of one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fate {
    /// It arrives `delay_s` after it was sent.
    Delivered {
        /// Latency plus jitter (s).
        delay_s: f64,
    },
    /// It never arrives.
    Dropped(DropCause),
}

impl Fate {
    /// The delay in whole ticks of `period_s` (rounded up: a sample is never used before it has
    /// arrived), for a clock that advances in ticks (lockstep, the in-process run); `None` if
    /// dropped.
    pub fn delay_ticks(&self, period_s: f64) -> Option<u64> {
        match *self {
            Fate::Delivered { delay_s } => Some((delay_s / period_s - 1e-9).ceil().max(0.0) as u64),
            Fate::Dropped(_) => None,
        }
    }
}

/// The burst chain starts afresh, from its stationary distribution, at every multiple of this
/// many sequence numbers. So its state at any sequence number is a walk of fewer steps than
/// this from a known start, and every receiver finds the same state however many samples it
/// missed or wherever it began. A bad spell that crosses a block's start is cut there (at a
/// spell of 5 samples on average, one spell in about 800).
pub const CHAIN_BLOCK: u64 = 4096;

/// What a draw is for: each (link, sequence number) has one independent stream per purpose.
#[derive(Debug, Clone, Copy)]
enum Purpose {
    Fate = 1,
    Chain = 2,
}

/// A directed link (sender -> receiver) of one run: its parameters, its seed and its burst
/// chain's state.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    params: LinkParams,
    /// The run's seed, spread: a pseudo-random function of it, so that two seeds never give
    /// two links the same streams by a pattern in their bits.
    run_key: u64,
    from: u32,
    to: u32,
    /// The burst chain: the last sequence number it was stepped to, and whether it is bad.
    chain: Option<(u64, bool)>,
}

impl Link {
    /// The link from aircraft `from` to aircraft `to` in a run of seed `seed`.
    pub fn new(params: LinkParams, seed: u64, from: u32, to: u32) -> Self {
        Self {
            params,
            run_key: Pcg64Mcg::seed_from_u64(seed).random::<u64>(),
            from,
            to,
            chain: None,
        }
    }

    /// Its parameters.
    pub fn params(&self) -> &LinkParams {
        &self.params
    }

    fn rng(&self, seq: u64, purpose: Purpose) -> Pcg64Mcg {
        // Sender, receiver and purpose in the top 24 bits, the sequence number below: distinct
        // inputs give distinct seeds for any sequence number below 2^40 (174 years at 200 Hz),
        // and `seed_from_u64` spreads neighbouring seeds into unrelated streams.
        let key = (u64::from(self.from & 0x3ff) << 54)
            | (u64::from(self.to & 0x3ff) << 44)
            | ((purpose as u64) << 40)
            | (seq & ((1 << 40) - 1));
        Pcg64Mcg::seed_from_u64(self.run_key ^ key)
    }

    /// Whether the burst chain is bad at `seq`, stepping it there.
    fn bad_at(&mut self, burst: Burst, seq: u64) -> bool {
        let block = seq - seq % CHAIN_BLOCK;
        let (mut at, mut bad) = match self.chain {
            Some((at, bad)) if (block..=seq).contains(&at) => (at, bad),
            // First in this block (or behind the chain: a sender that restarted its count):
            // the block's start, drawn from the stationary distribution.
            _ => {
                let u = self.rng(block, Purpose::Chain).random::<f64>();
                (block, u < burst.stationary_bad())
            }
        };
        while at < seq {
            at += 1;
            let u = self.rng(at, Purpose::Chain).random::<f64>();
            bad = if bad {
                u >= burst.p_bad_to_good
            } else {
                u < burst.p_good_to_bad
            };
        }
        self.chain = Some((at, bad));
        bad
    }

    /// The fate of the sample of sequence number `seq`, sent when the receiver was
    /// `distance_m` away (a distance that is not a number is out of range). The same sample
    /// has the same fate whichever others were judged, in whichever order; judging in the
    /// order of the sequence numbers walks the burst chain once, other orders walk it again
    /// (at most [`CHAIN_BLOCK`] steps).
    pub fn judge(&mut self, seq: u64, distance_m: f64) -> Fate {
        // The chain's state is a function of the sequence number alone, out of range or not;
        // walking it here keeps the next judgement's walk short.
        let bad = self.params.burst.map(|b| (b, self.bad_at(b, seq)));
        if self
            .params
            .range_m
            .is_some_and(|r| distance_m.is_nan() || distance_m > r)
        {
            return Fate::Dropped(DropCause::OutOfRange);
        }
        let mut rng = self.rng(seq, Purpose::Fate);
        let (u_loss, u_burst, u_jitter) = (
            rng.random::<f64>(),
            rng.random::<f64>(),
            rng.random::<f64>(),
        );
        if u_loss < self.params.loss {
            return Fate::Dropped(DropCause::Loss);
        }
        if let Some((b, bad)) = bad {
            let loss = if bad { b.loss_bad } else { b.loss_good };
            if u_burst < loss {
                return Fate::Dropped(DropCause::Burst);
            }
        }
        Fate::Delivered {
            delay_s: self.params.latency_s + u_jitter * self.params.jitter_s,
        }
    }
}

#[cfg(test)]
mod tests;
