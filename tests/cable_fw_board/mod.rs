//! A board running `firmware/cable-fw` in the simavr harness, and a tiny client of the
//! cable-fw protocol (docs/cable-fw-protocol.md) of the tests' own: its CRC, line parser
//! and frame builder are independent of cable-serial's decoder, so the two cross-check
//! each other. Shared by tests/cable_fw_emulator.rs and examples/cable_fw_soak.rs.
#![allow(dead_code)]

use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

/// CRC-16/CCITT-FALSE: polynomial 0x1021, initial 0xFFFF, no reflection, no final XOR.
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in bytes {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// `#<id> <body>*<CRC>\n`.
pub fn frame(id: u8, body: &str) -> Vec<u8> {
    let inner = format!("{id} {body}");
    format!("#{inner}*{:04X}\n", crc16(inner.as_bytes())).into_bytes()
}

/// One checked line from the board.
#[derive(Clone, Debug, PartialEq)]
pub struct Line {
    pub kind: char,
    pub seq: u8,
    pub fields: Vec<String>,
}

impl Line {
    pub fn field(&self, i: usize) -> &str {
        &self.fields[i]
    }
    pub fn int(&self, i: usize) -> i64 {
        self.fields[i].parse().expect("a number field")
    }
}

/// A number as the protocol writes it: `-?(0|[1-9][0-9]*)`, no `-0`.
fn canonical_number(s: &str) -> bool {
    let digits = s.strip_prefix('-').unwrap_or(s);
    !digits.is_empty()
        && digits.bytes().all(|b| b.is_ascii_digit())
        && (digits == "0" || !digits.starts_with('0'))
        && s != "-0"
}

/// Parses one line (without its `\r\n`); `None` for anything that is not a valid line.
pub fn parse_line(raw: &[u8]) -> Option<Line> {
    if raw.len() + 2 > 64 {
        return None;
    }
    let text = std::str::from_utf8(raw).ok()?;
    let (body, crc) = text.rsplit_once('*')?;
    if crc.len() != 4 || !crc.bytes().all(|b| matches!(b, b'0'..=b'9' | b'A'..=b'F')) {
        return None;
    }
    if u16::from_str_radix(crc, 16).ok()? != crc16(body.as_bytes()) {
        return None;
    }
    let mut parts = body.split(' ');
    let kind = parts.next()?;
    let kind = match kind.as_bytes() {
        [k @ b'A'..=b'Z'] => *k as char,
        _ => return None,
    };
    let seq = parts.next()?;
    if !canonical_number(seq) {
        return None;
    }
    let seq: u8 = seq.parse().ok()?;
    let fields: Vec<String> = parts.map(str::to_owned).collect();
    if fields.iter().any(String::is_empty) {
        return None;
    }
    let numbers_ok = |idx: &[usize]| {
        idx.iter()
            .all(|&i| fields.get(i).is_some_and(|f| canonical_number(f)))
    };
    let ok = match kind {
        'B' => fields.len() == 3 && fields[0] == "cable-fw",
        'I' => fields.len() == 4 && fields[0] == "cable-fw" && numbers_ok(&[3]),
        'S' => {
            fields.len() == 5
                && numbers_ok(&[0, 1, 2, 3])
                && fields[4].len() == 3
                && fields[4].bytes().all(|b| b".mslwe".contains(&b))
        }
        'D' => fields.len() == 4 && numbers_ok(&[0, 2]) && (fields[3] == "-" || numbers_ok(&[3])),
        'A' => fields.len() == 2 && (fields[0] == "-" || numbers_ok(&[0])),
        _ => false,
    };
    ok.then_some(Line { kind, seq, fields })
}

/// The repository's root (this file lives in tests/cable_fw_board/).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

pub fn harness_path() -> PathBuf {
    std::env::var_os("CABLE_D9_HARNESS")
        .map_or(root().join("target/firmware/cable-d9-harness"), PathBuf::from)
}

pub fn firmware_path() -> PathBuf {
    std::env::var_os("CABLE_FW_FIRMWARE").map_or(root().join("target/firmware/cable-fw.elf"), PathBuf::from)
}

/// The harness and cable-fw.elf are built (`bash scripts/build-firmware.sh`).
pub fn built() -> bool {
    harness_path().is_file() && firmware_path().is_file()
}

/// The plant's truth, from the harness's `--pulses` file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Truth {
    /// Net signed edges of each tendon since the harness started (wind positive).
    pub pulses: [i64; 3],
    pub moving: bool,
}

/// One emulated Uno running cable-fw, with its port open.
pub struct Board {
    child: Child,
    control: Option<ChildStdin>,
    port: File,
    lines: Receiver<Vec<u8>>,
    pulses: PathBuf,
    last_seq: Option<u8>,
    /// Lines whose CRC or form was wrong (line noise).
    pub noise: u32,
    /// Lines missing by their sequence numbers.
    pub gaps: u32,
    /// Every valid line in order.
    pub log: Vec<Line>,
    /// The last status line.
    pub status: Option<Line>,
    next_id: u8,
}

impl Board {
    /// Starts the harness with `extra` arguments (always `--control-stdin` and
    /// `--pulses`) and opens its port. `scratch` is a directory for the truth file.
    pub fn start(scratch: &Path, extra: &[&str]) -> Board {
        std::fs::create_dir_all(scratch).unwrap();
        let pulses = scratch.join("pulses.txt");
        let _ = std::fs::remove_file(&pulses);
        let mut child = Command::new(harness_path())
            .arg("--firmware")
            .arg(firmware_path())
            .arg("--pulses")
            .arg(&pulses)
            .arg("--control-stdin")
            .args(extra)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start cable-d9-harness");
        let mut out = BufReader::new(child.stdout.take().unwrap());
        let path = loop {
            let mut l = String::new();
            assert!(
                out.read_line(&mut l).unwrap() > 0,
                "the harness ended before its pty line"
            );
            if let Some(p) = l.trim().strip_prefix("pty ") {
                break p.to_owned();
            }
        };
        std::thread::spawn(move || std::io::copy(&mut out, &mut std::io::sink()));
        let port = OpenOptions::new()
            .read(true)
            .write(true)
            .open(&path)
            .expect("open the pty");
        let mut reader = port.try_clone().unwrap();
        let (tx, rx) = channel();
        std::thread::spawn(move || {
            let mut buf = [0u8; 256];
            let mut line = Vec::new();
            while let Ok(n) = reader.read(&mut buf) {
                if n == 0 {
                    break;
                }
                for &b in &buf[..n] {
                    if b == b'\n' {
                        if line.last() == Some(&b'\r') {
                            line.pop();
                        }
                        if tx.send(std::mem::take(&mut line)).is_err() {
                            return;
                        }
                    } else if line.len() < 256 {
                        line.push(b);
                    }
                }
            }
        });
        let control = child.stdin.take();
        Board {
            child,
            control,
            port,
            lines: rx,
            pulses,
            last_seq: None,
            noise: 0,
            gaps: 0,
            log: Vec::new(),
            status: None,
            next_id: 1,
        }
    }

    /// A fresh frame id (1..=255, wrapping).
    pub fn id(&mut self) -> u8 {
        let id = self.next_id;
        self.next_id = if id == 255 { 1 } else { id + 1 };
        id
    }

    /// Sends `body` under a fresh id; returns the id and the answer.
    pub fn cmd(&mut self, body: &str) -> (u8, String) {
        let id = self.id();
        (id, self.command(id, body))
    }

    /// Starts a move with `body` (G, M or R) and waits for the `D` line of each tendon
    /// in `tendons` that carries its id, feeding the host watchdog with pings meanwhile.
    /// Returns the D lines (tendon order) and the wall time from the answer to the last.
    pub fn move_and_wait(&mut self, body: &str, tendons: &[u8], timeout: Duration) -> (Vec<Line>, Duration) {
        let (id, answer) = self.cmd(body);
        assert_eq!(answer, "ok", "#{id} {body}");
        let start = Instant::now();
        let mut done: Vec<Option<Line>> = vec![None; tendons.len()];
        let end = start + timeout;
        let mut next_ping = Instant::now() + Duration::from_millis(300);
        let idstr = id.to_string();
        while done.iter().any(Option::is_none) {
            let now = Instant::now();
            assert!(
                now < end,
                "#{id} {body}: no D for every tendon within {timeout:?}: {done:?}"
            );
            if now >= next_ping {
                let p = self.id();
                self.send_frame(p, "P");
                next_ping = now + Duration::from_millis(300);
            }
            if let Some(l) = self.next(Duration::from_millis(100)) {
                if l.kind == 'D' && l.fields[3] == idstr {
                    let t = l.int(0) as u8;
                    if let Some(k) = tendons.iter().position(|&x| x == t) {
                        done[k] = Some(l);
                    }
                }
            }
        }
        (done.into_iter().map(Option::unwrap).collect(), start.elapsed())
    }

    pub fn send(&mut self, bytes: &[u8]) {
        self.port.write_all(bytes).unwrap();
    }

    pub fn send_frame(&mut self, id: u8, body: &str) {
        let f = frame(id, body);
        self.send(&f);
    }

    /// A line on the harness's control input (`stall I`, `free I`, `reset`, `noise P`).
    pub fn control(&mut self, line: &str) {
        let c = self.control.as_mut().unwrap();
        writeln!(c, "{line}").unwrap();
        c.flush().unwrap();
    }

    /// The next valid line, within `timeout`.
    pub fn next(&mut self, timeout: Duration) -> Option<Line> {
        let end = Instant::now() + timeout;
        loop {
            let left = end.checked_duration_since(Instant::now())?;
            let raw = match self.lines.recv_timeout(left) {
                Ok(raw) => raw,
                Err(RecvTimeoutError::Timeout) => return None,
                Err(RecvTimeoutError::Disconnected) => panic!("the port closed"),
            };
            if raw.is_empty() {
                // the empty line before a boot line (docs/cable-fw-protocol.md)
                continue;
            }
            let Some(line) = parse_line(&raw) else {
                self.noise += 1;
                continue;
            };
            if line.kind == 'B' {
                self.last_seq = None;
            }
            if let Some(prev) = self.last_seq {
                let gap = line.seq.wrapping_sub(prev).wrapping_sub(1);
                self.gaps += u32::from(gap);
            }
            self.last_seq = Some(line.seq);
            if line.kind == 'S' {
                self.status = Some(line.clone());
            }
            self.log.push(line.clone());
            return Some(line);
        }
    }

    /// Reads lines until one satisfies `want`, within `timeout`.
    pub fn wait_for(&mut self, timeout: Duration, mut want: impl FnMut(&Line) -> bool) -> Option<Line> {
        let end = Instant::now() + timeout;
        loop {
            let left = end.checked_duration_since(Instant::now())?;
            let line = self.next(left)?;
            if want(&line) {
                return Some(line);
            }
        }
    }

    /// The answer to frame `id`.
    pub fn answer(&mut self, id: u8, timeout: Duration) -> Option<String> {
        let id = id.to_string();
        self.wait_for(timeout, |l| l.kind == 'A' && l.fields[0] == id)
            .map(|l| l.fields[1].clone())
    }

    /// Sends a frame and returns its answer, resending (same id) as the protocol says.
    pub fn command(&mut self, id: u8, body: &str) -> String {
        for _ in 0..3 {
            self.send_frame(id, body);
            if let Some(a) = self.answer(id, Duration::from_millis(1500)) {
                return a;
            }
        }
        panic!("no answer to #{id} {body}");
    }

    /// The positions of the latest status line.
    pub fn positions(&self) -> [i64; 3] {
        let s = self.status.as_ref().expect("a status line");
        [s.int(1), s.int(2), s.int(3)]
    }

    pub fn state(&self) -> String {
        self.status.as_ref().expect("a status line").fields[4].clone()
    }

    /// Waits for the next status line and returns it.
    pub fn fresh_status(&mut self) -> Line {
        self.wait_for(Duration::from_secs(3), |l| l.kind == 'S')
            .expect("a status line")
    }

    /// The plant's truth now.
    pub fn truth(&self) -> Truth {
        for _ in 0..50 {
            if let Ok(s) = std::fs::read_to_string(&self.pulses) {
                let v: Vec<i64> = s.split_whitespace().filter_map(|x| x.parse().ok()).collect();
                if v.len() >= 4 {
                    return Truth {
                        pulses: [v[0], v[1], v[2]],
                        moving: v[3] != 0,
                    };
                }
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        panic!("no truth file {}", self.pulses.display());
    }

    /// The truth once the plant rests (the file is rewritten every 20 ms of board time).
    pub fn truth_at_rest(&self) -> Truth {
        for _ in 0..200 {
            let t = self.truth();
            if !t.moving {
                std::thread::sleep(Duration::from_millis(60));
                let u = self.truth();
                if u == t {
                    return t;
                }
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        panic!("the plant never rests");
    }
}

impl Drop for Board {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// xorshift64*: the tests' targets, reproducible.
pub struct Rng(pub u64);

impl Rng {
    pub fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(2685821657736338717)
    }
    /// Uniform in lo..=hi.
    pub fn range(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next() % (hi - lo + 1) as u64) as i64
    }
}
