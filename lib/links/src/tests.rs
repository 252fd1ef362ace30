use super::*;

fn params(loss: f64, burst: Option<Burst>) -> LinkParams {
    LinkParams::new(0.1, 0.02, loss, burst, None).unwrap()
}

/// Counts of each fate over sequence numbers `seqs`, at distance 0.
fn tally(link: &mut Link, seqs: impl Iterator<Item = u64>) -> (u64, u64, u64) {
    let (mut delivered, mut loss, mut burst) = (0, 0, 0);
    for seq in seqs {
        match link.judge(seq, 0.0) {
            Fate::Delivered { .. } => delivered += 1,
            Fate::Dropped(DropCause::Loss) => loss += 1,
            Fate::Dropped(DropCause::Burst) => burst += 1,
            Fate::Dropped(DropCause::OutOfRange) => unreachable!("no range set"),
        }
    }
    (delivered, loss, burst)
}

#[test]
fn parameters_out_of_range_are_refused_by_name() {
    let bad = [
        LinkParams::new(-0.1, 0.0, 0.0, None, None),
        LinkParams::new(0.1, f64::NAN, 0.0, None, None),
        LinkParams::new(0.1, 0.0, 1.5, None, None),
        LinkParams::new(0.1, 0.0, 0.0, None, Some(0.0)),
    ];
    let names: Vec<&str> = bad
        .iter()
        .map(|r| match r {
            Err(LinkError::OutOfRange { name, .. }) => *name,
            Ok(_) => "accepted",
        })
        .collect();
    assert_eq!(names, ["latency_s", "jitter_s", "loss", "range_m"]);
    assert!(matches!(
        Burst::new(0.1, 0.0, 0.0, 1.0),
        Err(LinkError::OutOfRange {
            name: "burst.p_bad_to_good",
            ..
        })
    ));
    let e = LinkParams::new(0.1, 0.0, 2.0, None, None).unwrap_err();
    assert_eq!(e.to_string(), "loss = 2: must be in [0, 1]");
}

#[test]
fn a_perfect_link_delivers_everything_at_once() {
    let mut link = Link::new(LinkParams::PERFECT, 1, 0, 1);
    for seq in 0..1000 {
        assert_eq!(link.judge(seq, 1e9), Fate::Delivered { delay_s: 0.0 });
    }
}

#[test]
fn every_delay_lies_in_the_latency_plus_jitter_and_averages_its_middle() {
    let mut link = Link::new(params(0.0, None), 3, 1, 2);
    let n = 20_000;
    let mut sum = 0.0;
    for seq in 0..n {
        let Fate::Delivered { delay_s } = link.judge(seq, 0.0) else {
            panic!("no loss set")
        };
        assert!((0.1..0.12).contains(&delay_s), "{delay_s}");
        sum += delay_s;
    }
    // A uniform draw of width 20 ms: the mean of n has a standard deviation of
    // 20 ms / sqrt(12 n) = 0.04 ms; five of them.
    let mean = sum / n as f64;
    assert!(
        (mean - 0.11).abs() < 5.0 * 0.02 / (12.0 * n as f64).sqrt(),
        "{mean}"
    );
}

#[test]
fn independent_loss_loses_its_share() {
    let mut link = Link::new(params(0.1, None), 11, 0, 2);
    let n = 100_000u64;
    let (_, lost, _) = tally(&mut link, 0..n);
    // Binomial: mean n p, standard deviation sqrt(n p (1 - p)) = 95; five of them.
    let sigma = (n as f64 * 0.1 * 0.9).sqrt();
    assert!((lost as f64 - 0.1 * n as f64).abs() < 5.0 * sigma, "{lost}");
}

#[test]
fn bursts_lose_the_chains_stationary_share_in_spells_of_its_mean_length() {
    // Bad one sample in 21 on average (0.01 / (0.01 + 0.2)), in spells of 5, everything lost
    // while bad, nothing while good.
    let burst = Burst::new(0.01, 0.2, 0.0, 1.0).unwrap();
    assert!((burst.stationary_loss() - 0.01 / 0.21).abs() < 1e-12);
    let mut link = Link::new(params(0.0, Some(burst)), 5, 2, 0);
    let n = 400_000u64;
    let mut lost = 0u64;
    let mut spells = 0u64;
    let mut in_spell = false;
    for seq in 0..n {
        let dropped = link.judge(seq, 0.0) == Fate::Dropped(DropCause::Burst);
        lost += u64::from(dropped);
        spells += u64::from(dropped && !in_spell);
        in_spell = dropped;
    }
    // Correlated samples: the variance of the share grows by (1 + l) / (1 - l), l = 1 - 0.01
    // - 0.2 the chain's second eigenvalue.
    let p = burst.stationary_loss();
    let l = 1.0 - 0.01 - 0.2;
    let sigma = (n as f64 * p * (1.0 - p) * (1.0 + l) / (1.0 - l)).sqrt();
    assert!((lost as f64 - p * n as f64).abs() < 5.0 * sigma, "{lost}");
    // About n p / 5 spells, each of mean length 5 (a geometric length: standard deviation of
    // the mean sqrt(1 - 0.2) / 0.2 / sqrt(spells)).
    let mean_spell = lost as f64 / spells as f64;
    let sd = (0.8f64).sqrt() / 0.2 / (spells as f64).sqrt();
    assert!(
        (mean_spell - burst.mean_bad_spell()).abs() < 5.0 * sd,
        "{mean_spell} over {spells} spells"
    );
}

#[test]
fn a_fate_does_not_depend_on_which_other_samples_were_judged() {
    let burst = Burst::new(0.05, 0.3, 0.01, 0.7).unwrap();
    let p = params(0.05, Some(burst));
    let mut every = Link::new(p, 42, 1, 0);
    let all: Vec<Fate> = (0..3000).map(|seq| every.judge(seq, 0.0)).collect();
    // A receiver that missed two samples in three (lost by its transport) judges the rest alike.
    let mut sparse = Link::new(p, 42, 1, 0);
    for seq in (0..3000).step_by(3) {
        assert_eq!(sparse.judge(seq, 0.0), all[seq as usize], "seq {seq}");
    }
    // So does one that starts late, one that judges backwards, and one that judges a sample
    // again.
    let mut late = Link::new(p, 42, 1, 0);
    for seq in 1234..3000 {
        assert_eq!(late.judge(seq, 0.0), all[seq as usize], "seq {seq}");
    }
    let mut backwards = Link::new(p, 42, 1, 0);
    for seq in (0..3000).rev().step_by(7) {
        assert_eq!(backwards.judge(seq, 0.0), all[seq as usize], "seq {seq}");
        assert_eq!(
            backwards.judge(seq, 0.0),
            all[seq as usize],
            "seq {seq} again"
        );
    }
    // Across a block's start too.
    let mut across = Link::new(p, 42, 1, 0);
    let walked: Vec<Fate> = (0..2 * CHAIN_BLOCK + 5)
        .map(|s| across.judge(s, 0.0))
        .collect();
    let mut jump = Link::new(p, 42, 1, 0);
    for seq in [
        CHAIN_BLOCK - 1,
        CHAIN_BLOCK,
        CHAIN_BLOCK + 3,
        2 * CHAIN_BLOCK + 4,
    ] {
        assert_eq!(jump.judge(seq, 0.0), walked[seq as usize], "seq {seq}");
    }
}

#[test]
fn links_and_seeds_draw_unrelated_streams() {
    let p = params(0.5, None);
    let fates = |seed, from, to| {
        let mut link = Link::new(p, seed, from, to);
        (0..10_000)
            .map(|seq| matches!(link.judge(seq, 0.0), Fate::Dropped(_)))
            .collect::<Vec<bool>>()
    };
    let base = fates(1, 0, 1);
    for other in [fates(1, 1, 0), fates(2, 0, 1), fates(1, 0, 2)] {
        // Two independent fair coins agree half the time: 5000 +- 5 x 50.
        let agree = base.iter().zip(&other).filter(|(a, b)| a == b).count();
        assert!((agree as f64 - 5000.0).abs() < 250.0, "{agree}");
    }
    assert_eq!(base, fates(1, 0, 1));
}

#[test]
fn beyond_its_range_nothing_arrives_and_the_chain_still_steps() {
    let burst = Burst::new(0.1, 0.1, 0.0, 1.0).unwrap();
    let p = LinkParams::new(0.0, 0.0, 0.0, Some(burst), Some(300.0)).unwrap();
    let mut near = Link::new(p, 9, 0, 1);
    let mut away_then_near = Link::new(p, 9, 0, 1);
    for seq in 0..2000 {
        let fate = near.judge(seq, 299.0);
        // Out of range for the first half: dropped, whatever the chain says.
        let other = away_then_near.judge(seq, if seq < 1000 { 301.0 } else { 299.0 });
        if seq < 1000 {
            assert_eq!(other, Fate::Dropped(DropCause::OutOfRange));
        } else {
            assert_eq!(other, fate, "seq {seq}");
        }
    }
    assert_eq!(
        near.judge(2000, f64::NAN),
        Fate::Dropped(DropCause::OutOfRange)
    );
}

#[test]
fn delays_round_up_to_whole_ticks() {
    let ticks = |delay_s| Fate::Delivered { delay_s }.delay_ticks(0.005);
    assert_eq!(ticks(0.0), Some(0));
    assert_eq!(ticks(0.1), Some(20));
    assert_eq!(ticks(0.1001), Some(21));
    assert_eq!(ticks(0.0049), Some(1));
    assert_eq!(Fate::Dropped(DropCause::Loss).delay_ticks(0.005), None);
}

#[test]
fn a_delay_line_gives_the_newest_due_and_never_an_older_one_after_it() {
    let mut line = DelayLine::default();
    // Sent in order, arriving out of order (jitter).
    line.send(10, 1, &1u32);
    line.send(14, 2, &2);
    line.send(12, 3, &3);
    assert_eq!(line.take_due(9), None);
    assert_eq!(line.take_due(10).map(|a| (a.seq, *a.value)), Some((1, 1)));
    assert_eq!(line.in_flight(), 2);
    // At 12 sample 3 is due; at 14 sample 2 arrives, older than 3: superseded.
    assert_eq!(line.take_due(13).map(|a| a.seq), Some(3));
    assert_eq!(line.take_due(20), None);
    assert_eq!(line.superseded(), 1);
    assert_eq!(line.in_flight(), 0);
    // Two due at once: the newer is used, the older superseded.
    line.send(30, 4, &4);
    line.send(31, 5, &5);
    assert_eq!(line.take_due(31).map(|a| a.seq), Some(5));
    assert_eq!(line.superseded(), 2);
}

#[test]
fn a_delay_line_reuses_its_storage() {
    let mut line: DelayLine<Vec<u8>> = DelayLine::default();
    for seq in 0..100u64 {
        line.send(seq + 3, seq, &vec![seq as u8; 16]);
        if let Some(a) = line.take_due(seq) {
            assert_eq!(a.seq + 3, seq);
            assert_eq!(a.value[0], a.seq as u8);
        }
    }
    // Three on the way at once, plus the one just taken: never more slots than that.
    assert!(line.slots_len() <= 4, "{}", line.slots_len());
}

#[test]
fn a_table_overrides_link_by_link_and_the_later_override_holds() {
    let base = LinkParams::new(0.1, 0.0, 0.0, None, None).unwrap();
    let a = LinkParams::new(0.2, 0.0, 0.0, None, None).unwrap();
    let b = LinkParams::new(0.3, 0.0, 0.0, None, None).unwrap();
    let table = LinkTable {
        seed: 1,
        default: base,
        overrides: vec![
            LinkOverride {
                from: 0,
                to: 1,
                params: a,
            },
            LinkOverride {
                from: 0,
                to: 1,
                params: b,
            },
        ],
    };
    assert_eq!(table.params(0, 1), b);
    assert_eq!(table.params(1, 0), base);
    assert_eq!(table.params(2, 1), base);
}

#[test]
fn an_inbound_judges_holds_and_counts_what_each_link_did() {
    let table = LinkTable {
        seed: 5,
        default: LinkParams::new(0.2, 0.0, 0.3, None, None).unwrap(),
        overrides: vec![],
    };
    let mut inbound = Inbound::new(&table, 3, 2);
    let mut alone = table.link(0, 2);
    let mut used = 0;
    for seq in 0..1000u64 {
        let sent_at = seq * 20;
        let fate = inbound.offer(0, seq, 10.0, sent_at, 0.005, &seq).unwrap();
        // The same fate as the link judges alone.
        assert_eq!(fate, alone.judge(seq, 10.0));
        // 200 ms is 40 ticks: due two sends later.
        if let Some(a) = inbound.take_due(0, sent_at) {
            assert_eq!(sent_at - a.seq * 20, 40);
            used += 1;
        }
    }
    let c = inbound.count(0);
    assert_eq!(c.sent, 1000);
    assert_eq!(c.delivered + c.dropped(), 1000);
    assert_eq!(c.dropped_loss, c.dropped());
    assert!((250..350).contains(&c.dropped_loss), "{c:?}");
    // The last two delivered were still on their way at the end.
    assert!(
        used >= c.delivered - 2 && used <= c.delivered,
        "{used} {c:?}"
    );
    // A repeat is neither judged nor counted; a gap is counted lost.
    assert_eq!(inbound.offer(0, 999, 10.0, 0, 0.005, &0), None);
    inbound.offer(0, 1005, 10.0, 0, 0.005, &0).unwrap();
    assert_eq!(inbound.count(0).lost, 5);
    // Itself, and aircraft not in the run, are no senders.
    assert_eq!(inbound.offer(2, 0, 0.0, 0, 0.005, &0), None);
    assert_eq!(inbound.offer(7, 0, 0.0, 0, 0.005, &0), None);
    assert_eq!(inbound.count(1), LinkCount::default());
}
