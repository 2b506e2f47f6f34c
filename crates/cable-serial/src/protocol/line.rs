//! One count line, `c1 c2 c3 ` and CRLF: the firmware's format and its parser.

use std::io::Write;

use super::decoder::FaultKind;

/// One count line: the three counters as the firmware printed them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Sample {
    /// count1, count2, count3: pulses counted on both edges, in both directions, since
    /// the last reset, modulo 2^16.
    pub counts: [i16; 3],
}

impl Sample {
    /// Appends the line exactly as the firmware prints it: `c1 c2 c3 ` and CRLF.
    pub fn encode(&self, out: &mut Vec<u8>) {
        // Writing to a Vec cannot fail.
        let _ = write!(
            out,
            "{} {} {} \r\n",
            self.counts[0], self.counts[1], self.counts[2]
        );
    }

    /// The number of bytes of the encoded line, CRLF included.
    pub fn line_len(&self) -> usize {
        let digits = |v: i16| {
            let mut n = if v < 0 { 2 } else { 1 };
            let mut a = v.unsigned_abs();
            while a >= 10 {
                a /= 10;
                n += 1;
            }
            n
        };
        self.counts.iter().map(|&c| digits(c) + 1).sum::<usize>() + 2
    }
}

/// Parses the content of one line (terminators removed): exactly three fields, each a
/// signed decimal as Arduino's `print(int)` writes it (`0`, or an optional `-` and digits
/// without a leading zero) followed by one space.
pub fn parse_line(line: &[u8]) -> Result<[i16; 3], FaultKind> {
    let mut out = [0i32; 3];
    let mut i = 0;
    for value in out.iter_mut() {
        let neg = line.get(i) == Some(&b'-');
        if neg {
            i += 1;
        }
        let start = i;
        let mut v: i32 = 0;
        while let Some(&d) = line.get(i).filter(|d| d.is_ascii_digit()) {
            // Saturate well above the i16 range: a long run of digits is out of range,
            // not an overflow.
            v = (v * 10 + i32::from(d - b'0')).min(1_000_000);
            i += 1;
        }
        let digits = i - start;
        if digits == 0 || (digits > 1 && line[start] == b'0') || (neg && v == 0) {
            return Err(FaultKind::Garbage { position: start });
        }
        if line.get(i) != Some(&b' ') {
            return Err(FaultKind::Garbage { position: i });
        }
        i += 1;
        *value = if neg { -v } else { v };
    }
    if i != line.len() {
        return Err(FaultKind::Garbage { position: i });
    }
    let mut counts = [0i16; 3];
    for (f, (&v, c)) in out.iter().zip(counts.iter_mut()).enumerate() {
        *c = i16::try_from(v).map_err(|_| FaultKind::OutOfRange { field: f as u8 })?;
    }
    Ok(counts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::MAX_VALID_LINE_LEN;

    #[test]
    fn encodes_like_arduino_println() {
        let mut v = Vec::new();
        Sample {
            counts: [0, -32768, 32767],
        }
        .encode(&mut v);
        assert_eq!(v, b"0 -32768 32767 \r\n");
        for counts in [[0, 0, 0], [-1, 10, -32768], [32767, -32768, 9], [123, -45, 6789]] {
            let s = Sample { counts };
            let mut v = Vec::new();
            s.encode(&mut v);
            assert_eq!(s.line_len(), v.len(), "{counts:?}");
            assert!(v.len() <= MAX_VALID_LINE_LEN);
        }
    }

    #[test]
    fn parses_valid_lines() {
        assert_eq!(parse_line(b"0 0 0 "), Ok([0, 0, 0]));
        assert_eq!(parse_line(b"-32768 32767 -1 "), Ok([-32768, 32767, -1]));
        assert_eq!(parse_line(b"12 345 6789 "), Ok([12, 345, 6789]));
    }

    #[test]
    fn rejects_malformed_lines_with_position() {
        let g = |p| Err(FaultKind::Garbage { position: p });
        assert_eq!(parse_line(b"1 2 3"), g(5), "missing trailing space");
        assert_eq!(parse_line(b"1 2 "), g(4), "two fields");
        assert_eq!(parse_line(b"1 2 3 4 "), g(6), "four fields");
        assert_eq!(parse_line(b"1  2 3 "), g(2), "double space");
        assert_eq!(parse_line(b"01 2 3 "), g(0), "leading zero");
        assert_eq!(parse_line(b"-0 2 3 "), g(1), "negative zero");
        assert_eq!(parse_line(b"+1 2 3 "), g(0), "plus sign");
        assert_eq!(parse_line(b"1 - 3 "), g(3), "lone minus");
        assert_eq!(parse_line(b"1 2 x "), g(4));
        assert_eq!(parse_line(b" 1 2 3 "), g(0));
        assert_eq!(parse_line(b"1\t2 3 "), g(1));
        assert_eq!(parse_line(b"1 2 3 \xff"), g(6));
        assert_eq!(parse_line(b""), g(0));
    }

    #[test]
    fn rejects_numbers_out_of_range() {
        assert_eq!(parse_line(b"32768 0 0 "), Err(FaultKind::OutOfRange { field: 0 }));
        assert_eq!(
            parse_line(b"0 -32769 0 "),
            Err(FaultKind::OutOfRange { field: 1 })
        );
        assert_eq!(
            parse_line(b"0 0 99999999999999 "),
            Err(FaultKind::OutOfRange { field: 2 })
        );
    }
}
