//! The closed loop of issue 16 on its benchmark rig, in small: plant
//! `thesis_robot_selected.json` (the truth), model `thesis_robot.json` (what the
//! controller knows; the two miss each other by about 21 mm RMS), the default simulated
//! tracker, count-exact moves, at most 30 moves, random reachable targets. Scored by the
//! TRUE final tip error (the plant's tip at the final counts). The full benchmark is
//! `cargo run --release -p cable-track --example closed_loop`.

use std::path::Path;

use cable_core::IkSolver;
use cable_track::bench_rig::{reachable_targets, run_targets, ExactActuator, RigResult};
use cable_track::LoopOptions;

fn load(name: &str) -> Box<IkSolver<f64>> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/calibration")
        .join(name);
    let file = cable_io::CalibrationFile::load(&path).expect("calibration");
    cable_calib::ik::solver(&file, name).expect("solver")
}

fn within(results: &[RigResult], mm: f64) -> usize {
    results.iter().filter(|r| r.true_error_m <= mm * 1e-3).count()
}

#[test]
fn count_exact_closed_loop_reaches_targets_the_model_misses_by_centimetres() {
    let plant = load("thesis_robot_selected.json");
    let model = load("thesis_robot.json");
    let (_, targets, _) = reachable_targets(&plant, &model, 60, 3);
    let options = LoopOptions::default();
    let results = run_targets(&plant, &model, &targets, &options, |at, _| ExactActuator { at }).unwrap();
    let no_restarts = {
        let mut o = options;
        o.control.restarts = 0;
        run_targets(&plant, &model, &targets, &o, |at, _| ExactActuator { at }).unwrap()
    };
    let (ok, ok4, ok_without) = (
        within(&results, 2.5),
        within(&results, 4.0),
        within(&no_restarts, 2.5),
    );
    println!(
        "60 targets: {ok} within 2.5 mm, {ok4} within 4 mm; without restarts {ok_without} within 2.5 mm"
    );
    for r in &results {
        assert!(r.moves <= 30, "{} moves", r.moves);
        // "reached" means the filtered measured error is within the 1.5 mm tolerance; with
        // 0.5 mm tracker noise averaged over 8 samples the true error is then within 2.5 mm
        if r.outcome == "reached" {
            assert!(
                r.true_error_m <= 2.5e-3,
                "reached but {} mm off",
                r.true_error_m * 1e3
            );
        }
    }
    // measured: 56 of 60 within 2.5 mm, 60 within 4 mm; without restarts 44
    assert!(ok >= 54, "{ok} of 60 within 2.5 mm");
    assert!(ok4 >= 58, "{ok4} of 60 within 4 mm");
    assert!(ok >= ok_without + 6, "restarts should help: {ok} vs {ok_without}");
}
