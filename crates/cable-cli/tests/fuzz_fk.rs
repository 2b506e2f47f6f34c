//! The `fk` part of the issue-12 fuzz suite: random garbage CSV files (good rows, rows far
//! beyond the data, non-numbers, NaN, huge counts, wrong field counts, stray quotes and
//! bytes) through the built binary, with `--errors raise` and `--errors nan`. Asserted:
//! no panic (exit 0 or 2 only, one-line error naming the file and line); with `nan`,
//! exit 0 means one output row per input row, NaN only in rows whose status is not `ok`.
//! [`CASES`] files, each run both ways; `-- --nocapture` prints the count.

use std::process::Command;

mod common;
use common::*;

/// Files tried (each with both `--errors` modes).
const CASES: usize = 60;

/// A small deterministic generator (xorshift64), so a failure reproduces.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    /// A count: inside the data, far beyond it (all tendons pulled: often no shape).
    fn count(&mut self) -> String {
        if self.below(3) == 0 {
            format!("{}", 150 + self.below(400))
        } else {
            format!("{}", self.below(100))
        }
    }
    /// A malformed or implausible field.
    fn garbage(&mut self) -> String {
        ["nan", "inf", "1e300", "abc", "", "-5", "\"7\"", "1e20", "0x10"][self.below(9) as usize].into()
    }
}

#[test]
fn fk_on_garbage_files() {
    let d = scratch("fuzz-fk");
    let cal = data("calibration/thesis_robot.json");
    let mut rng = Rng(0x1234_5678_9abc_def1);
    let (mut exit0, mut exit2, mut nan_rows) = (0, 0, 0);
    for case in 0..CASES {
        let rows = 1 + rng.below(12) as usize;
        let mut text = String::from("sigma1,sigma2,sigma3,sigma4,sigma5,sigma6\n");
        for _ in 0..rows {
            let fields = if rng.below(40) == 0 { 5 } else { 6 };
            let mut row: Vec<String> = (0..fields).map(|_| rng.count()).collect();
            if rng.below(25) == 0 {
                let k = rng.below(fields as u64) as usize;
                row[k] = rng.garbage();
            }
            text.push_str(&row.join(","));
            text.push('\n');
        }
        if rng.below(20) == 0 {
            text.push_str("\u{0}\u{7f}garbage");
        }
        let file = write(&d, &format!("case{case}.csv"), &text);
        for mode in ["raise", "nan"] {
            let o = Command::new(BIN)
                .args(["fk", "--calib", p(&cal), p(&file), "--errors", mode])
                .output()
                .unwrap();
            let err = stderr(&o);
            let code = o.status.code();
            assert!(
                matches!(code, Some(0) | Some(2)),
                "case {case} {mode}: {code:?} {err}\n{text}"
            );
            assert!(!err.contains("panicked"), "case {case}: {err}");
            if code == Some(2) {
                exit2 += 1;
                let first = err.lines().next().unwrap_or_default();
                assert!(first.contains(&format!("case{case}.csv:")), "case {case}: {err}");
                continue;
            }
            exit0 += 1;
            let out = stdout(&o);
            let mut lines = out.lines();
            let header = lines.next().unwrap();
            let body: Vec<&str> = lines.collect();
            assert_eq!(body.len(), rows, "case {case} {mode}:\n{out}");
            for line in body {
                let f: Vec<&str> = line.split(',').collect();
                let nan = f[..3]
                    .iter()
                    .any(|v| v.parse::<f64>().map_or(true, |x| !x.is_finite()));
                if mode == "nan" {
                    assert!(header.ends_with(",status"), "{header}");
                    assert_eq!(
                        nan,
                        f[3] != "ok",
                        "case {case}: silent NaN or a NaN with ok: {line}"
                    );
                    nan_rows += usize::from(nan);
                } else {
                    assert!(!nan, "case {case}: silent NaN: {line}");
                }
            }
        }
    }
    println!(
        "robustness: fk on garbage files: {CASES} files x 2 modes = {} runs ({exit0} exit 0, {exit2} exit 2, {nan_rows} NaN rows)",
        2 * CASES
    );
    assert!(
        exit0 > 0 && exit2 > 0 && nan_rows > 0,
        "the generator should give every outcome"
    );
}
