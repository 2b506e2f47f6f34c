//! CSV recordings of samples, flushed line by line.
//!
//! Columns: `t_s,board,c1,c2,c3,p1,p2,p3`, and `x_m,y_m,z_m` (the robot's tip) when the
//! recording has a pose. `t_s` is seconds since the driver opened the ports, `c1..c3` the
//! counters as received, `p1..p3` the signed positions (counts, wind positive). Every line
//! is written and flushed before [`Recorder::record`] returns, so the file is complete up
//! to the last sample however the program ends (the device vanishing, Ctrl-C).

use std::fs::File;
use std::io::{self, Write};
use std::path::Path;

use crate::driver::Reading;

/// The header without and with pose columns.
pub const HEADER: &str = "t_s,board,c1,c2,c3,p1,p2,p3";
/// The pose columns appended to [`HEADER`].
pub const POSE_HEADER: &str = ",x_m,y_m,z_m";

/// Writes samples as CSV.
#[derive(Debug)]
pub struct Recorder<W: Write> {
    out: W,
    with_pose: bool,
    lines: u64,
}

impl Recorder<File> {
    /// Creates (truncates) `path` and writes the header.
    pub fn create(path: impl AsRef<Path>, with_pose: bool) -> io::Result<Self> {
        Self::new(File::create(path)?, with_pose)
    }
}

impl<W: Write> Recorder<W> {
    /// A recorder on `out`; writes the header. With `with_pose`, every line has the tip
    /// columns (empty when the model could not place the tip for those counts).
    pub fn new(mut out: W, with_pose: bool) -> io::Result<Self> {
        writeln!(out, "{HEADER}{}", if with_pose { POSE_HEADER } else { "" })?;
        out.flush()?;
        Ok(Self {
            out,
            with_pose,
            lines: 0,
        })
    }

    /// Writes one sample and flushes.
    pub fn record(&mut self, r: &Reading) -> io::Result<()> {
        let [c1, c2, c3] = r.counts;
        let [p1, p2, p3] = r.position;
        write!(self.out, "{:.6},{},{c1},{c2},{c3},{p1},{p2},{p3}", r.t, r.board)?;
        if self.with_pose {
            match r.tip {
                Some([x, y, z]) => write!(self.out, ",{x:.6},{y:.6},{z:.6}")?,
                None => write!(self.out, ",,,")?,
            }
        }
        writeln!(self.out)?;
        self.out.flush()?;
        self.lines += 1;
        Ok(())
    }

    /// Lines written, header excluded.
    pub fn lines(&self) -> u64 {
        self.lines
    }

    /// The writer back.
    pub fn into_inner(self) -> W {
        self.out
    }
}

/// One row of a recording read back (for tests and tools).
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Seconds since start.
    pub t: f64,
    /// Board index.
    pub board: usize,
    /// Counters as received.
    pub counts: [i16; 3],
    /// Signed positions.
    pub position: [i64; 3],
    /// Tip (m), when recorded.
    pub tip: Option<[f64; 3]>,
}

/// Parses a recording written by [`Recorder`]; the error names the line (1-based).
pub fn parse(text: &str) -> Result<Vec<Row>, String> {
    let mut lines = text.lines();
    let header = lines.next().ok_or("empty recording")?;
    let with_pose = match header {
        h if h == HEADER => false,
        h if h.strip_prefix(HEADER) == Some(POSE_HEADER) => true,
        h => return Err(format!("line 1: unexpected header {h:?}")),
    };
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let n = i + 2;
        let f: Vec<&str> = line.split(',').collect();
        let want = if with_pose { 11 } else { 8 };
        if f.len() != want {
            return Err(format!("line {n}: {} fields, expected {want}", f.len()));
        }
        let bad = |c: usize| format!("line {n}, column {}: {:?}", c + 1, f[c]);
        let num = |c: usize| f[c].parse::<f64>().map_err(|_| bad(c));
        let cnt = |c: usize| f[c].parse::<i16>().map_err(|_| bad(c));
        let pos = |c: usize| f[c].parse::<i64>().map_err(|_| bad(c));
        let tip = if with_pose && !f[8].is_empty() {
            Some([num(8)?, num(9)?, num(10)?])
        } else {
            None
        };
        rows.push(Row {
            t: num(0)?,
            board: f[1].parse().map_err(|_| bad(1))?,
            counts: [cnt(2)?, cnt(3)?, cnt(4)?],
            position: [pos(5)?, pos(6)?, pos(7)?],
            tip,
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_and_reads_back() {
        let mut r = Recorder::new(Vec::new(), true).unwrap();
        let a = Reading {
            t: 0.5,
            board: 1,
            counts: [1, -2, 3],
            position: [4, -5, 6],
            tip: Some([0.01, -0.02, 0.33]),
        };
        let b = Reading { tip: None, ..a };
        r.record(&a).unwrap();
        r.record(&b).unwrap();
        assert_eq!(r.lines(), 2);
        let text = String::from_utf8(r.into_inner()).unwrap();
        assert!(
            text.starts_with("t_s,board,c1,c2,c3,p1,p2,p3,x_m,y_m,z_m\n0.500000,1,1,-2,3,4,-5,6,0.010000,")
        );
        let rows = parse(&text).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].counts, [1, -2, 3]);
        assert_eq!(rows[0].tip, Some([0.01, -0.02, 0.33]));
        assert_eq!(rows[1].tip, None);
        assert!(parse("t_s,board\n").is_err());
        assert!(parse(&format!("{HEADER}\n1,0,1,2\n"))
            .unwrap_err()
            .starts_with("line 2"));
    }
}
