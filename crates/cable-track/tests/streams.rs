//! The live tip sources against real sockets: the simulated tracker server over TCP, a
//! UDP sender, and a tracker that goes silent.

use std::net::{TcpListener, UdpSocket};
use std::sync::Arc;
use std::time::Duration;

use cable_track::sample::TipSample;
use cable_track::{FilterOptions, SimTrackerSettings, TipStream, TrackError, TrackerServer};

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn the_tracker_server_streams_the_truth_with_its_noise() {
    let truth = [0.01, 0.02, 0.7];
    let settings = SimTrackerSettings {
        rate_hz: 200.0,
        latency_ms: 5.0,
        ..SimTrackerSettings::default()
    };
    let server = TrackerServer::spawn(Arc::new(move || Some(truth)), settings).unwrap();
    let stream = TipStream::open(&server.url(), None, &settings, None).unwrap();
    let filter = FilterOptions {
        samples: 32,
        settle_s: 0.02,
        silence_s: 2.0,
    };
    let m = stream.measure(&filter).unwrap();
    assert_eq!(m.samples, 32);
    // the mean of 32 samples of 0.5 mm per axis: 4 sigma of its norm is
    // 4 x 0.5 / sqrt(32) x sqrt(3) = 1.2 mm
    assert!(distance(m.tip_m, truth) < 1.2e-3, "{:?}", m.tip_m);
    // the scatter of the samples is the configured noise: 0.5 mm / sqrt(32) per axis
    assert!(
        m.standard_error_m > 0.04e-3 && m.standard_error_m < 0.2e-3,
        "{}",
        m.standard_error_m
    );
}

#[test]
fn udp_datagrams_are_lines_and_a_bad_one_is_named() {
    let port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let stream = TipStream::open(
        &format!("udp://127.0.0.1:{port}"),
        None,
        &SimTrackerSettings::default(),
        None,
    )
    .unwrap();
    let sender = std::thread::spawn(move || {
        let s = UdpSocket::bind("127.0.0.1:0").unwrap();
        for i in 0..40 {
            let line = if i == 30 {
                "{\"t_s\": 1, \"tip_m\": [0, 0]}".to_string()
            } else {
                TipSample {
                    t_s: i as f64 * 0.01,
                    tip_m: [0.0, 0.0, 0.5],
                    cov_m2: None,
                    frame: None,
                }
                .to_line()
            };
            s.send_to(line.as_bytes(), ("127.0.0.1", port)).unwrap();
            std::thread::sleep(Duration::from_millis(10));
        }
    });
    let filter = FilterOptions {
        samples: 4,
        settle_s: 0.0,
        silence_s: 2.0,
    };
    let m = stream.measure(&filter).unwrap();
    assert_eq!(m.tip_m, [0.0, 0.0, 0.5]);
    // keep measuring until the bad datagram (number 31) stops the stream
    let e = loop {
        match stream.measure(&filter) {
            Ok(_) => continue,
            Err(e) => break e,
        }
    };
    sender.join().unwrap();
    assert!(matches!(e, TrackError::Line { line: 31, .. }), "{e}");
    assert!(e.to_string().contains("`tip_m`"), "{e}");
}

#[test]
fn a_silent_tracker_is_an_error_not_a_wait() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let stream = TipStream::open(
        &format!("tcp://127.0.0.1:{port}"),
        None,
        &SimTrackerSettings::default(),
        None,
    )
    .unwrap();
    let _conn = listener.accept().unwrap();
    let filter = FilterOptions {
        silence_s: 0.3,
        ..FilterOptions::default()
    };
    let start = std::time::Instant::now();
    let e = stream.measure(&filter).unwrap_err();
    assert!(matches!(e, TrackError::Silent { .. }), "{e}");
    assert!(start.elapsed() < Duration::from_secs(2));
    assert!(e.to_string().contains("silent"), "{e}");
}
