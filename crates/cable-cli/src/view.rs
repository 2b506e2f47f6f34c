//! The live view of the robot: one line per board (counters as received and signed
//! positions) and a line for the tip. On a terminal it is redrawn in place at most 20
//! times a second; otherwise it is written as plain lines, at most once per period.

use std::io::{self, Write};
use std::time::{Duration, Instant};

use cable_serial::driver::Reading;
use crossterm::cursor::MoveToPreviousLine;
use crossterm::queue;
use crossterm::terminal::{self, Clear, ClearType};

/// The fastest redraw in place.
const IN_PLACE_PERIOD: Duration = Duration::from_millis(50);

/// The live view. Feed it samples with [`View::update`], call [`View::draw`] often.
#[derive(Debug)]
pub struct View {
    boards: Vec<Option<Reading>>,
    fresh: Vec<bool>,
    with_tip: bool,
    in_place: bool,
    raw: bool,
    period: Duration,
    last: Option<Instant>,
    drawn: u16,
    changed: bool,
    /// Lines shown under the boards (in place only): status and help of `teleop`.
    pub footer: Vec<String>,
}

impl View {
    /// A view of `boards` boards; `with_tip` when a calibration places the tip;
    /// `in_place` on a terminal, else plain lines at most once per `plain_period`.
    pub fn new(boards: usize, with_tip: bool, in_place: bool, plain_period: Duration) -> Self {
        Self {
            boards: vec![None; boards],
            fresh: vec![false; boards],
            with_tip,
            in_place,
            raw: false,
            period: if in_place { IN_PLACE_PERIOD } else { plain_period },
            last: None,
            drawn: 0,
            changed: false,
            footer: Vec::new(),
        }
    }

    /// Ends lines with CR LF (the terminal is in raw mode).
    pub fn raw(mut self) -> Self {
        self.raw = true;
        self
    }

    /// Takes a sample.
    pub fn update(&mut self, r: &Reading) {
        if let Some(slot) = self.boards.get_mut(r.board) {
            *slot = Some(*r);
            self.fresh[r.board] = true;
            self.changed = true;
        }
    }

    /// Marks the view as changed (the footer was edited).
    pub fn touch(&mut self) {
        self.changed = true;
    }

    fn eol(&self) -> &'static str {
        if self.raw {
            "\r\n"
        } else {
            "\n"
        }
    }

    /// The latest tip, from the latest sample of any board.
    fn tip(&self) -> Option<[f64; 3]> {
        self.boards
            .iter()
            .flatten()
            .max_by(|a, b| a.t.total_cmp(&b.t))
            .and_then(|r| r.tip)
    }

    /// Draws when something changed and the period has passed (always with `force`).
    pub fn draw(&mut self, out: &mut impl Write, force: bool) -> io::Result<()> {
        let due = self.last.is_none_or(|t| t.elapsed() >= self.period);
        if !(self.changed && (due || force)) {
            return Ok(());
        }
        self.last = Some(Instant::now());
        self.changed = false;
        if self.in_place {
            self.draw_in_place(out)
        } else {
            self.draw_plain(out)
        }
    }

    fn draw_in_place(&mut self, out: &mut impl Write) -> io::Result<()> {
        let mut lines: Vec<String> = self
            .boards
            .iter()
            .enumerate()
            .map(|(i, r)| match r {
                Some(r) => board_line(r),
                None => format!("board {i}  (no line yet)"),
            })
            .collect();
        if self.with_tip {
            lines.push(tip_line(self.tip()));
        }
        lines.extend(self.footer.iter().cloned());
        // A line that wraps would throw the count of lines to move up off: cut each to the
        // terminal's width.
        let width = terminal::size().map_or(usize::MAX, |(w, _)| usize::from(w.max(2)) - 1);
        for l in &mut lines {
            if let Some((cut, _)) = l.char_indices().nth(width) {
                l.truncate(cut);
            }
        }
        if self.drawn > 0 {
            queue!(out, MoveToPreviousLine(self.drawn))?;
        }
        for l in &lines {
            queue!(out, Clear(ClearType::CurrentLine))?;
            write!(out, "{l}{}", self.eol())?;
        }
        queue!(out, Clear(ClearType::FromCursorDown))?;
        self.drawn = u16::try_from(lines.len()).unwrap_or(u16::MAX);
        out.flush()
    }

    fn draw_plain(&mut self, out: &mut impl Write) -> io::Result<()> {
        let mut t = None;
        for (r, fresh) in self.boards.iter().zip(self.fresh.iter_mut()) {
            if let (Some(r), true) = (r, *fresh) {
                writeln!(out, "{:8.3} s  {}", r.t, board_line(r))?;
                t = Some(r.t);
                *fresh = false;
            }
        }
        if let (true, Some(t)) = (self.with_tip, t) {
            writeln!(out, "{t:8.3} s  {}", tip_line(self.tip()))?;
        }
        out.flush()
    }

    /// Prints a message above the view (in place: the view is redrawn under it).
    pub fn message(&mut self, out: &mut impl Write, msg: &str) -> io::Result<()> {
        if self.in_place && self.drawn > 0 {
            queue!(
                out,
                MoveToPreviousLine(self.drawn),
                Clear(ClearType::FromCursorDown)
            )?;
            self.drawn = 0;
            self.changed = true;
        }
        write!(out, "{msg}{}", self.eol())?;
        self.draw(out, true)
    }
}

/// `board 0  counts    40     0     0  position    +40     +0     +0`.
pub fn board_line(r: &Reading) -> String {
    let [c1, c2, c3] = r.counts;
    let [p1, p2, p3] = r.position;
    format!(
        "board {}  counts {c1:6} {c2:6} {c3:6}  position {p1:+7} {p2:+7} {p3:+7}",
        r.board
    )
}

/// `tip  x  +12.3 mm  y   -4.5 mm  z +330.1 mm`, or why there is none.
pub fn tip_line(tip: Option<[f64; 3]>) -> String {
    match tip {
        Some(p) => format!("tip  {}", fmt_mm(p)),
        None => "tip  (outside what the model places)".into(),
    }
}

/// `x  +12.3 mm  y   -4.5 mm  z +330.1 mm`.
pub fn fmt_mm([x, y, z]: [f64; 3]) -> String {
    format!(
        "x {:+7.1} mm  y {:+7.1} mm  z {:+7.1} mm",
        x * 1e3,
        y * 1e3,
        z * 1e3
    )
}
