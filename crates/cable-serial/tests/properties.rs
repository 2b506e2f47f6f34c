//! Property tests: the decoder on arbitrary input, encode/decode round trips, and the
//! whole driver against in-process simulated boards on virtual time (deterministic).

use std::sync::Arc;

use proptest::collection::vec;
use proptest::prelude::*;

use cable_serial::clock::VirtualClock;
use cable_serial::driver::{GotoOptions, Options, Quiet, Robot, Update};
use cable_serial::protocol::{Decoder, DecoderConfig, Event, FaultKind, Sample, MAX_LINE_LEN};
use cable_serial::sim::{self, SimConfig, VirtualBoard};
use cable_serial::tracker::TrackEvent;

fn counts() -> impl Strategy<Value = [i16; 3]> {
    [any::<i16>(), any::<i16>(), any::<i16>()]
}

/// Counts that move by at most `step` per line, as a counter does.
fn walk(step: i16) -> impl Strategy<Value = Vec<[i16; 3]>> {
    (counts(), vec([0..=step, 0..=step, 0..=step], 0..60)).prop_map(|(start, steps)| {
        let mut c = start;
        let mut out = vec![c];
        for s in steps {
            for i in 0..3 {
                c[i] = c[i].wrapping_add(s[i]);
            }
            out.push(c);
        }
        out
    })
}

fn encode(samples: &[[i16; 3]]) -> Vec<u8> {
    let mut v = Vec::new();
    for &counts in samples {
        Sample { counts }.encode(&mut v);
    }
    v
}

fn decode_in_pieces(d: &mut Decoder, bytes: &[u8], cuts: &[usize]) -> Vec<Event> {
    let mut cuts: Vec<usize> = cuts.iter().map(|c| c % (bytes.len() + 1)).collect();
    cuts.sort_unstable();
    let mut events = Vec::new();
    let mut at = 0;
    for c in cuts.into_iter().chain([bytes.len()]) {
        d.feed(&bytes[at..c], |e| events.push(e));
        at = c;
    }
    events
}

fn samples_of(events: &[Event]) -> Vec<[i16; 3]> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::Sample(s) => Some(s.counts),
            Event::Fault(_) => None,
        })
        .collect()
}

proptest! {
    #[test]
    fn arbitrary_bytes_never_panic_and_stay_bounded(bytes in vec(any::<u8>(), 0..2000), cuts in vec(any::<usize>(), 0..8)) {
        let mut d = Decoder::default();
        let events = decode_in_pieces(&mut d, &bytes, &cuts);
        let ends = bytes.iter().filter(|&&b| b == b'\r' || b == b'\n').count();
        // At most one event per line end, plus one overlong report per line and a
        // released torn-check line.
        prop_assert!(events.len() <= 2 * ends + 2, "{} events for {} line ends", events.len(), ends);
        for e in &events {
            if let Event::Fault(f) = e {
                prop_assert!(f.bytes.as_bytes().len() <= MAX_LINE_LEN);
                prop_assert!(!f.bytes.as_bytes().contains(&b'\n') && !f.bytes.as_bytes().contains(&b'\r'));
            }
        }
        d.flush(|_| {});
    }

    #[test]
    fn encoded_samples_decode_back(samples in vec(counts(), 0..100), cuts in vec(any::<usize>(), 0..10)) {
        let bytes = encode(&samples);
        let mut d = Decoder::new(DecoderConfig { max_step: 0, skip_first_line: false });
        let events = decode_in_pieces(&mut d, &bytes, &cuts);
        prop_assert_eq!(events.len(), samples.len(), "no faults");
        prop_assert_eq!(samples_of(&events), samples);
    }

    #[test]
    fn counter_like_streams_pass_the_torn_check_unchanged(samples in walk(40), cuts in vec(any::<usize>(), 0..10)) {
        let bytes = encode(&samples);
        let mut d = Decoder::new(DecoderConfig { skip_first_line: false, ..DecoderConfig::default() });
        let events = decode_in_pieces(&mut d, &bytes, &cuts);
        prop_assert_eq!(samples_of(&events), samples);
    }

    #[test]
    fn a_torn_line_is_dropped_and_nothing_else(samples in walk(20), at in any::<usize>(), ch in 0usize..3, low in any::<bool>()) {
        prop_assume!(samples.len() >= 3);
        let at = 1 + at % (samples.len() - 2);
        let mut torn = samples.clone();
        // A torn read: the high byte off by one, either way.
        torn[at][ch] = torn[at][ch].wrapping_add(if low { 256 } else { -256 });
        let mut d = Decoder::new(DecoderConfig { skip_first_line: false, ..DecoderConfig::default() });
        let events = d.feed_collect(&encode(&torn));
        let mut expected = samples.clone();
        expected.remove(at);
        prop_assert_eq!(samples_of(&events), expected);
        let torn_faults = events.iter().filter(|e| matches!(e, Event::Fault(f) if matches!(f.kind, FaultKind::TornValue { .. }))).count();
        prop_assert_eq!(torn_faults, 1);
    }

    #[test]
    fn garbage_between_lines_does_not_hide_them(
        samples in vec(counts(), 1..30),
        junk in vec(vec(any::<u8>().prop_filter("no line ends", |b| *b != b'\r' && *b != b'\n'), 0..80), 1..30),
    ) {
        let mut bytes = Vec::new();
        for (s, j) in samples.iter().zip(junk.iter().cycle()) {
            bytes.extend_from_slice(j);
            bytes.push(b'\n');
            Sample { counts: *s }.encode(&mut bytes);
        }
        let mut d = Decoder::new(DecoderConfig { max_step: 0, skip_first_line: false });
        let got = samples_of(&d.feed_collect(&bytes));
        // A junk line may itself parse as a line of three numbers; every real line is
        // there, in order.
        let mut it = got.iter();
        for s in &samples {
            prop_assert!(it.any(|g| g == s), "{:?} missing", s);
        }
    }
}

fn board_targets() -> impl Strategy<Value = [i64; 3]> {
    [-60i64..160, -60i64..160, -60i64..160]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// The driver's positions equal the simulator's truth after any sequence of gotos,
    /// with noisy speeds, coasting and torn reads.
    #[test]
    fn driver_tracks_the_truth_through_random_gotos(
        targets in vec(board_targets(), 1..5),
        seed in any::<u64>(),
        noise in 0.0f64..0.2,
        coast in 0.0f64..4.0,
        tear in 0.0f64..1.0,
        origin in counts(),
    ) {
        let clock = Arc::new(VirtualClock::new());
        let cfg = SimConfig { speed_noise: noise, coast_counts: coast, tear_probability: tear, counter_origin: origin, ..SimConfig::default() };
        let board = VirtualBoard::new(&cfg, seed, Arc::clone(&clock));
        let options = Options { clock: clock.clone(), ..Options::default() };
        let calib = sim::demo_robot(1).unwrap();
        let mut robot = Robot::from_links(vec![("virtual".to_string(), board)], Some(calib), options).unwrap();
        let mut odd = Vec::new();
        let mut obs = |u: &Update| {
            if let Update::Tracking { event, .. } = u {
                if !matches!(event, TrackEvent::Started(_) | TrackEvent::ResetObserved(_)) {
                    odd.push(*event);
                }
            }
        };
        let opts = GotoOptions { force: true, ..GotoOptions::default() };
        for t in targets {
            let report = robot.goto(0, t, &opts, &mut obs).unwrap();
            prop_assert!(report.reached, "{:?}", report);
        }
        robot.wait_idle(0, &mut obs).unwrap();
        let end = robot.elapsed() + 1.0;
        while robot.elapsed() < end {
            if let Some(u) = robot.next_update(0.01).unwrap() {
                obs(&u);
            }
        }
        prop_assert!(odd.is_empty(), "{:?}", odd);
        let link = robot.link(0).unwrap();
        prop_assert!(link.is_idle());
        prop_assert_eq!(robot.position(0).unwrap(), link.true_position());
    }
}

#[test]
fn virtual_board_torn_reads_after_a_rollover_are_dropped() {
    // Counters start just below a multiple of 256, so the first moves roll the low byte
    // over and every such line is torn.
    let clock = Arc::new(VirtualClock::new());
    // Fast moves (20 counts, four times the default) keep edges arriving when the low
    // byte rolls over.
    let cfg = SimConfig {
        tear_probability: 1.0,
        counts_per_move: [[20.0; 2]; 3],
        counter_origin: [250, 500, 1020],
        ..SimConfig::default()
    };
    let board = VirtualBoard::new(&cfg, 3, Arc::clone(&clock));
    let options = Options {
        clock: clock.clone(),
        ..Options::default()
    };
    let mut robot = Robot::from_links(vec![("virtual".to_string(), board)], None, options).unwrap();
    let mut torn = 0;
    let report = robot
        .goto(0, [60, 60, 60], &GotoOptions::default(), &mut |u: &Update| {
            if let Update::Fault { fault, .. } = u {
                if fault.kind != FaultKind::PartialLine {
                    assert!(matches!(fault.kind, FaultKind::TornValue { .. }), "{fault}");
                    torn += 1;
                }
            }
        })
        .unwrap();
    assert!(report.reached);
    let sent = robot.link(0).unwrap().stats().torn_lines;
    assert!(sent >= 3, "{sent}");
    assert_eq!(torn, sent);
    robot.wait_idle(0, &mut Quiet).unwrap();
    let end = robot.elapsed() + 1.0;
    while robot.elapsed() < end {
        robot.next_update(0.01).unwrap();
    }
    assert_eq!(robot.position(0).unwrap(), robot.link(0).unwrap().true_position());
}
