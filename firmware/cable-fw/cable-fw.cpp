// cable-fw 1.0: our own firmware for the boards of the thesis robot (an Arduino Uno per
// section; continuous-rotation servos on pins 3, 5, 6 with trimmed stops; line-sensor
// encoders on pins 2, 4, 7). It keeps a signed 32-bit position per tendon, moves by
// count and stops on the count, enforces soft limits, detects stalls, stops on a silent
// host, and frames every line with a CRC-16. The wire protocol is specified in
// docs/cable-fw-protocol.md; the design choices are in PROVENANCE.md.
//
// Structure: the encoder interrupts only count edges (one increment each); everything
// else runs in loop(): the serial parser, one control step per tendon, the 10 Hz status
// line and the host watchdog. Output goes through a ring buffer of our own that is fed
// to the UART without blocking, so a burst of lines never stalls the control loop. No
// dynamic allocation, no String.

#include <Arduino.h>
#include <PinChangeInt.h>
#include <Servo.h>
#include <avr/io.h>
#include <avr/wdt.h>

// ---------------------------------------------------------------------------------------
// Reset cause: MCUSR read before anything else runs (.init3, before the C runtime's
// initialisation of .data/.bss; the variable lives in .noinit so that it keeps the
// value). On a genuine Uno the stock bootloader (optiboot 4.4) reads and clears MCUSR
// before it starts the sketch, so the sketch finds 0 and reports `unknown`; in simavr
// (no bootloader) and on a board programmed over ISP the cause is the true one.

uint8_t reset_flags __attribute__((section(".noinit")));

extern "C" void read_reset_flags(void) __attribute__((naked, used, section(".init3")));
extern "C" void read_reset_flags(void) {
  reset_flags = MCUSR;
  MCUSR = 0;
  wdt_disable();  // a watchdog reset leaves the watchdog running
}

static const char *reset_cause() {
  if (reset_flags & _BV(PORF)) return "power";
  if (reset_flags & _BV(BORF)) return "brownout";
  if (reset_flags & _BV(WDRF)) return "watchdog";
  if (reset_flags & _BV(EXTRF)) return "external";
  return "unknown";
}

// ---------------------------------------------------------------------------------------
// Hardware and tuning.

static const uint8_t ENCODER_PIN[3] = {2, 4, 7};
static const uint8_t SERVO_PIN[3] = {3, 5, 6};
// The trimmed stops, as pulse widths: D.9's stop values 94, 91, 93 through Servo.write's
// 544 + value * (2400 - 544) / 180. Wind (positive) is below the stop, as in D.9.
static const int16_t STOP_US[3] = {1513, 1482, 1502};

// Full servo speed: this far from the stop (us). 100 % of `V`.
static const int16_t FULL_US = 200;
// The slowest drive: just outside a continuous-rotation servo's deadband (about 20 us),
// slow enough that the servo coasts less than a count after its pulse returns to the stop.
static const int16_t CREEP_US = 26;
// Deceleration: the offset from the stop grows by this much per count still to go.
static const int16_t DECEL_US_PER_COUNT = 16;
// The servo's coast after its pulse returns to the stop (first-order lag, plus the up to
// 20 ms until the Servo library's next pulse carries the new width): the predicted coast
// is speed * COAST_MS, and the servo is stopped that many counts before the target.
static const uint16_t COAST_MS = 50;
// The quiet-time rule: an encoder without an edge this long means the tendon rests. The
// protocol's 100 ms is too short for a servo whose coast has a 40 ms time constant and
// whose stop reaches it up to a 20 ms frame late (an edge can follow the previous one by
// 105 ms): 150 ms (docs/cable-fw-protocol.md, "Moves").
static const uint16_t QUIET_MS = 150;
// The last count: the servo is driven at CREEP_US in bursts (BURST_ON_MS driven, then
// BURST_OFF_MS at its stop) so that it crosses the target's edge slowly enough to coast
// less than a count beyond it, even when the edge comes at the end of a burst.
static const uint16_t BURST_ON_MS = 60;
static const uint16_t BURST_OFF_MS = 60;
static const uint16_t STATUS_MS = 100;
static const uint16_t FRAME_TIMEOUT_MS = 100;
static const uint8_t FRAME_MAX = 48;  // a whole frame, '#' to '\n'

static const char VERSION[] = "cable-fw 1.0";

// ---------------------------------------------------------------------------------------
// Encoders: one increment per edge, nothing else in the interrupt.

static volatile uint16_t edges[3];

static void edge0() { edges[0]++; }
static void edge1() { edges[1]++; }
static void edge2() { edges[2]++; }

// ---------------------------------------------------------------------------------------
// Output: a ring buffer fed to the UART as room frees up, and the line framing.

static char out_ring[384];
static uint16_t out_head, out_tail;  // head: next write, tail: next read

static uint16_t out_free() {
  return (uint16_t)(sizeof out_ring - 1 - (uint16_t)(out_head - out_tail + sizeof out_ring) % sizeof out_ring);
}

static void out_pump() {
  int room = Serial.availableForWrite();
  while (room-- > 0 && out_tail != out_head) {
    Serial.write((uint8_t)out_ring[out_tail]);
    out_tail = (uint16_t)((out_tail + 1) % sizeof out_ring);
  }
}

static uint16_t crc16_ccitt_false(uint16_t crc, uint8_t b) {
  crc ^= (uint16_t)b << 8;
  for (uint8_t k = 0; k < 8; k++) crc = crc & 0x8000 ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
  return crc;
}

// One line under construction: TYPE SEQ FIELDS, then `line_send` adds *CRC\r\n.
static char line[64];
static uint8_t line_len;
static uint8_t seq;

static void put_char(char c) {
  if (line_len < sizeof line - 8) line[line_len++] = c;
}
static void put_str(const char *s) {
  while (*s) put_char(*s++);
}
static void put_u32(uint32_t v) {
  char digits[10];
  uint8_t n = 0;
  do {
    digits[n++] = (char)('0' + v % 10);
    v /= 10;
  } while (v);
  while (n) put_char(digits[--n]);
}
static void put_i32(int32_t v) {
  if (v < 0) {
    put_char('-');
    put_u32((uint32_t)0 - (uint32_t)v);
  } else {
    put_u32((uint32_t)v);
  }
}
static void put_id(int16_t id) {
  if (id < 0)
    put_char('-');
  else
    put_u32((uint32_t)id);
}

static void line_begin(char type) {
  line_len = 0;
  put_char(type);
  put_char(' ');
  put_u32(seq);
}

// Frames the line and queues it. Status lines are optional (dropped when the ring is
// short of room; the next follows in 100 ms); every other line waits for room.
static void line_send(bool optional) {
  uint16_t crc = 0xFFFF;
  for (uint8_t i = 0; i < line_len; i++) crc = crc16_ccitt_false(crc, (uint8_t)line[i]);
  static const char HEX_DIGITS[] = "0123456789ABCDEF";
  line[line_len++] = '*';
  for (int8_t s = 12; s >= 0; s -= 4) line[line_len++] = HEX_DIGITS[(crc >> s) & 0xF];
  line[line_len++] = '\r';
  line[line_len++] = '\n';
  if (optional && out_free() < line_len) return;
  while (out_free() < line_len) {
    out_pump();
    wdt_reset();
  }
  for (uint8_t i = 0; i < line_len; i++) {
    out_ring[out_head] = line[i];
    out_head = (uint16_t)((out_head + 1) % sizeof out_ring);
  }
  seq++;  // wraps 255 -> 0
  out_pump();
}

// ---------------------------------------------------------------------------------------
// Tendons.

enum Mode : uint8_t {
  IDLE,    // no move
  SETTLE,  // servo stopped, waiting for the encoder to be quiet, then on target or drive
  DRIVE,   // servo driven towards the target
  ENDING,  // stopped for a reason; the D line goes out once the tendon rests
};

enum Result : uint8_t { R_OK, R_STALL, R_LIMIT, R_WATCHDOG, R_STOP, R_TIMEOUT };
static const char *const RESULT_NAME[] = {"ok", "stall", "limit", "watchdog", "stop", "timeout"};

struct Tendon {
  int32_t pos;            // signed position (counts, wind positive)
  uint16_t seen;          // edges[] already counted
  int8_t dir;             // the direction the servo was last driven (+1 wind, -1 unwind)
  Mode mode;
  Result result;          // of an ENDING move
  char latched;           // '.', or 's' 'l' 'w' 'e' until the next move or C
  int32_t target;
  int16_t id;             // of the command that started the move, -1 for a key
  uint32_t move_start_ms;
  uint32_t budget_ms;
  uint32_t drive_start_ms;  // DRIVE entered (the bursts' phase)
  uint32_t driven_ms;       // time driven since the last edge or since DRIVE (stall)
  uint32_t last_control_ms;
  uint32_t stop_ms;         // servo last returned to its stop
  uint32_t last_edge_ms;
  uint32_t last_edge_us, edge_period_us;  // for the speed
  bool has_limits;
  bool inside_at_start;  // the move began within the limits (passing one stops it)
  int32_t min, max;
};

static Tendon tendon[3];
static Servo servo[3];

// Settings (defaults of the protocol; reset restores them).
static uint8_t speed_percent = 100;
static uint16_t jog_counts = 5;
static uint16_t watchdog_ms = 1000;
static uint16_t stall_ms = 300;

static int16_t last_ok_id = -1;
static uint32_t last_host_byte_ms;

static void servo_us(uint8_t i, int16_t offset_wind_us) {
  servo[i].writeMicroseconds(STOP_US[i] - offset_wind_us);
}

static void servo_stop(uint8_t i, uint32_t now) {
  servo_us(i, 0);
  tendon[i].stop_ms = now;
}

// Edges since the last call, counted in the direction the servo was last driven.
static void count_edges(uint8_t i, uint32_t now_ms, uint32_t now_us) {
  Tendon &t = tendon[i];
  uint8_t sreg = SREG;
  cli();
  uint16_t e = edges[i];
  SREG = sreg;
  uint16_t n = (uint16_t)(e - t.seen);
  if (!n) return;
  t.seen = e;
  t.pos += t.dir * (int32_t)n;
  t.edge_period_us = (now_us - t.last_edge_us) / n;
  t.last_edge_us = now_us;
  t.last_edge_ms = now_ms;
}

// Speed (counts/s) from the last edge period, bounded by the time since the last edge.
static uint16_t speed_cps(const Tendon &t, uint32_t now_us) {
  uint32_t since = now_us - t.last_edge_us;
  uint32_t period = t.edge_period_us > since ? t.edge_period_us : since;
  if (period < 1000) period = 1000;
  if (period > 1000000UL) return 0;
  return (uint16_t)(1000000UL / period);
}

static bool quiet(const Tendon &t, uint32_t now) {
  uint32_t last = t.last_edge_ms;
  if ((int32_t)(t.stop_ms - last) > 0) last = t.stop_ms;
  return now - last >= QUIET_MS;
}

static bool outside_limits(const Tendon &t, int32_t p) { return t.has_limits && (p < t.min || p > t.max); }

static void send_done(uint8_t i, Result r) {
  Tendon &t = tendon[i];
  line_begin('D');
  put_char(' ');
  put_u32(i + 1);
  put_char(' ');
  put_str(RESULT_NAME[r]);
  put_char(' ');
  put_i32(t.pos);
  put_char(' ');
  put_id(t.id);
  line_send(false);
}

// Stops a move for `r`; the D line follows once the tendon rests.
static void end_move(uint8_t i, Result r, char latch, uint32_t now) {
  Tendon &t = tendon[i];
  if (t.mode == IDLE || t.mode == ENDING) return;
  servo_stop(i, now);
  t.mode = ENDING;
  t.result = r;
  t.latched = latch;
}

// Starts (or replaces) a move of tendon i to `target`. The caller has checked limits.
static void start_move(uint8_t i, int32_t target, int16_t id, uint32_t now) {
  Tendon &t = tendon[i];
  int32_t dist = target - t.pos;
  if (dist < 0) dist = -dist;
  bool same_way = t.mode == DRIVE && (int32_t)t.dir * (target - t.pos) > 0;
  t.target = target;
  t.id = id;
  t.latched = '.';
  t.inside_at_start = !outside_limits(t, t.pos);
  t.move_start_ms = now;
  t.budget_ms = 2000UL + 50UL * (uint32_t)(dist > 1000000L ? 1000000L : dist);
  if (!same_way) {
    if (t.mode == DRIVE) servo_stop(i, now);
    t.mode = SETTLE;  // never reverse while the tendon still moves
  }
}

// The base (current target or position) for relative moves.
static int32_t move_base(const Tendon &t) { return t.mode == SETTLE || t.mode == DRIVE ? t.target : t.pos; }

static void control(uint8_t i, uint32_t now, uint32_t now_us) {
  Tendon &t = tendon[i];
  switch (t.mode) {
    case IDLE:
      return;
    case ENDING:
      if (quiet(t, now)) {
        t.mode = IDLE;
        send_done(i, t.result);
      }
      return;
    default:
      break;
  }
  if (t.inside_at_start && outside_limits(t, t.pos)) {
    end_move(i, R_LIMIT, 'l', now);
    return;
  }
  if (now - t.move_start_ms >= t.budget_ms) {
    end_move(i, R_TIMEOUT, '.', now);
    return;
  }
  int32_t rem = t.target - t.pos;
  if (t.mode == SETTLE) {
    if (!quiet(t, now)) return;
    if (rem == 0) {
      t.mode = IDLE;
      send_done(i, R_OK);
      return;
    }
    t.dir = rem > 0 ? 1 : -1;
    t.mode = DRIVE;
    t.drive_start_ms = now;
    t.driven_ms = 0;
    t.last_control_ms = now;
  }
  // DRIVE.
  int32_t ahead = rem * t.dir;  // counts still to go in the driven direction
  uint32_t coast = (uint32_t)speed_cps(t, now_us) * COAST_MS / 1000;
  if (ahead <= 0 || (uint32_t)ahead <= coast) {
    servo_stop(i, now);
    t.mode = SETTLE;
    return;
  }
  // Stall: driven this long (bursts' pauses not counted) without an edge.
  if (t.last_edge_ms == now) t.driven_ms = 0;
  if (t.driven_ms >= stall_ms) {
    end_move(i, R_STALL, 's', now);
    return;
  }
  bool burst_off = ahead == 1 && (now - t.drive_start_ms) % (BURST_ON_MS + BURST_OFF_MS) >= BURST_ON_MS;
  if (!burst_off) t.driven_ms += now - t.last_control_ms;
  t.last_control_ms = now;
  if (burst_off) {
    servo_us(i, 0);
    return;
  }
  int32_t cruise = (int32_t)FULL_US * speed_percent / 100;
  if (cruise < CREEP_US) cruise = CREEP_US;
  int32_t offset = CREEP_US + (int32_t)DECEL_US_PER_COUNT * (ahead - 1);
  if (offset > cruise) offset = cruise;
  servo_us(i, (int16_t)(offset * t.dir));
}

// ---------------------------------------------------------------------------------------
// Lines other than D.

static void send_version_fields(char type) {
  line_begin(type);
  put_char(' ');
  put_str(VERSION);
  put_char(' ');
  put_str(reset_cause());
}

static void send_status(uint32_t now) {
  line_begin('S');
  put_char(' ');
  put_u32(now);
  for (uint8_t i = 0; i < 3; i++) {
    put_char(' ');
    put_i32(tendon[i].pos);
  }
  put_char(' ');
  for (uint8_t i = 0; i < 3; i++) {
    const Tendon &t = tendon[i];
    char c = t.latched;
    if (c == '.' && t.mode != IDLE) c = 'm';
    put_char(c);
  }
  line_send(true);
}

static void send_answer(int16_t id, const char *what) {
  line_begin('A');
  put_char(' ');
  put_id(id);
  put_char(' ');
  put_str(what);
  line_send(false);
}

// ---------------------------------------------------------------------------------------
// Commands.

static void emergency_stop(uint32_t now) {
  for (uint8_t i = 0; i < 3; i++) {
    servo_stop(i, now);
    Tendon &t = tendon[i];
    if (t.mode != IDLE && t.mode != ENDING) {
      t.mode = ENDING;
      t.result = R_STOP;
    }
    if (t.mode == ENDING) t.result = R_STOP;
    t.latched = 'e';
  }
}

// '7': as D.9, the counters restart at zero at once; a tendon still coasting goes on
// counting from there, and its D (sent once it rests) carries that position.
static void stop_all_and_zero(uint32_t now) {
  for (uint8_t i = 0; i < 3; i++) {
    servo_stop(i, now);
    end_move(i, R_STOP, '.', now);
    tendon[i].pos = 0;
  }
}

static void jog(uint8_t i, int8_t sign, uint32_t now) {
  Tendon &t = tendon[i];
  int32_t target = move_base(t) + sign * (int32_t)jog_counts;
  if (outside_limits(t, target)) {
    // Refused: the tendon does not move; say so as a move that ended at a limit.
    if (t.mode == IDLE || t.mode == ENDING) {
      t.id = -1;
      send_done(i, R_LIMIT);
    }
    return;
  }
  start_move(i, target, -1, now);
}

static bool any_moving() {
  for (uint8_t i = 0; i < 3; i++)
    if (tendon[i].mode != IDLE) return true;
  return false;
}

// A frame's arguments: at most 3 signed 32-bit numbers.
enum Parse : uint8_t { P_OK, P_SYNTAX, P_RANGE };

// Parses one number of the protocol's form (-?(0|[1-9][0-9]*)) from s, advancing it.
static Parse parse_number(const char *&s, int32_t &out) {
  bool neg = false;
  if (*s == '-') {
    neg = true;
    s++;
  }
  if (*s < '0' || *s > '9') return P_SYNTAX;
  if (*s == '0' && s[1] >= '0' && s[1] <= '9') return P_SYNTAX;
  if (neg && *s == '0') return P_SYNTAX;
  uint32_t v = 0;
  bool overflow = false;
  while (*s >= '0' && *s <= '9') {
    uint8_t d = (uint8_t)(*s++ - '0');
    if (v > (0xFFFFFFFFUL - d) / 10) overflow = true;
    v = v * 10 + d;
  }
  if (overflow || v > (neg ? 2147483648UL : 2147483647UL)) {
    return P_RANGE;
  }
  out = neg ? (int32_t)((uint32_t)0 - v) : (int32_t)v;
  return P_OK;
}

static const char *execute(char cmd, const int32_t *a, uint8_t n, int16_t id, uint32_t now) {
  auto want = [&](uint8_t k) { return n == k; };
  switch (cmd) {
    case 'G': {
      if (!want(3)) return "syntax";
      for (uint8_t i = 0; i < 3; i++)
        if (outside_limits(tendon[i], a[i])) return "limit";
      for (uint8_t i = 0; i < 3; i++) start_move(i, a[i], id, now);
      return 0;
    }
    case 'M':
    case 'R': {
      if (!want(2)) return "syntax";
      if (a[0] < 1 || a[0] > 3) return "range";
      uint8_t i = (uint8_t)(a[0] - 1);
      int32_t target = a[1];
      if (cmd == 'R') {
        int64_t t64 = (int64_t)move_base(tendon[i]) + a[1];
        if (t64 > 2147483647LL || t64 < -2147483647LL - 1) return "range";
        target = (int32_t)t64;
      }
      if (outside_limits(tendon[i], target)) return "limit";
      start_move(i, target, id, now);
      return 0;
    }
    case 'V':
      if (!want(1)) return "syntax";
      if (a[0] < 1 || a[0] > 100) return "range";
      speed_percent = (uint8_t)a[0];
      return 0;
    case 'L':
      if (!want(3)) return "syntax";
      if (a[0] < 1 || a[0] > 3 || a[1] > a[2]) return "range";
      tendon[a[0] - 1].has_limits = true;
      tendon[a[0] - 1].min = a[1];
      tendon[a[0] - 1].max = a[2];
      return 0;
    case 'J':
      if (!want(1)) return "syntax";
      if (a[0] < 1 || a[0] > 1000) return "range";
      jog_counts = (uint16_t)a[0];
      return 0;
    case 'W':
      if (!want(1)) return "syntax";
      if (a[0] != 0 && (a[0] < 100 || a[0] > 60000)) return "range";
      watchdog_ms = (uint16_t)a[0];
      return 0;
    case 'T':
      if (!want(1)) return "syntax";
      if (a[0] < 50 || a[0] > 5000) return "range";
      stall_ms = (uint16_t)a[0];
      return 0;
    case 'P':
      return want(0) ? 0 : "syntax";
    case 'Z':
      if (!want(0)) return "syntax";
      if (any_moving()) return "busy";
      for (uint8_t i = 0; i < 3; i++) tendon[i].pos = 0;
      return 0;
    case 'C':
      if (!want(0)) return "syntax";
      for (uint8_t i = 0; i < 3; i++) tendon[i].latched = '.';
      return 0;
    default:
      return "syntax";
  }
}

// The frame in `frame` (the bytes after '#', without '\r\n').
static char frame[FRAME_MAX + 1];
static uint8_t frame_len;
static bool in_frame, discarding;
static uint32_t frame_start_ms;

static int8_t hex_digit(char c) {
  if (c >= '0' && c <= '9') return (int8_t)(c - '0');
  if (c >= 'A' && c <= 'F') return (int8_t)(c - 'A' + 10);
  return -1;
}

static void handle_frame(uint32_t now) {
  frame[frame_len] = 0;
  // The id, read before the CRC is known to be good (only to address the answer).
  int16_t id = -1;
  {
    const char *s = frame;
    int32_t v;
    if (parse_number(s, v) == P_OK && v >= 0 && v <= 255 && *s == ' ' && frame[0] != '-') id = (int16_t)v;
  }
  const char *star = 0;
  for (uint8_t k = 0; k < frame_len; k++)
    if (frame[k] == '*') star = frame + k;
  if (!star || frame + frame_len - star != 5) {
    send_answer(id, star ? "checksum" : "syntax");
    return;
  }
  uint16_t sent = 0;
  for (uint8_t k = 1; k <= 4; k++) {
    int8_t d = hex_digit(star[k]);
    if (d < 0) {
      send_answer(id, "checksum");
      return;
    }
    sent = (uint16_t)(sent << 4 | (uint8_t)d);
  }
  uint16_t crc = 0xFFFF;
  for (const char *p = frame; p < star; p++) crc = crc16_ccitt_false(crc, (uint8_t)*p);
  if (crc != sent) {
    send_answer(id, "checksum");
    return;
  }
  if (id < 0) {
    send_answer(-1, "syntax");
    return;
  }
  if (id == last_ok_id) {
    send_answer(id, "ok");  // a retransmission: answered again, not executed twice
    return;
  }
  // "<ID> <CMD> <ARGS...>"
  const char *s = frame;
  while (*s != ' ') s++;
  s++;
  char cmd = *s++;
  int32_t a[3];
  uint8_t n = 0;
  Parse err = P_OK;
  while (s < star && err == P_OK) {
    if (*s != ' ' || n == 3) {
      err = P_SYNTAX;
      break;
    }
    s++;
    err = parse_number(s, a[n]);
    if (err == P_OK) n++;
  }
  if (err == P_OK && s != star) err = P_SYNTAX;
  if (cmd < 'A' || cmd > 'Z') err = P_SYNTAX;
  if (err != P_OK) {
    send_answer(id, err == P_RANGE ? "range" : "syntax");
    return;
  }
  // Answer first (the A comes before any D the command causes), then run it; a
  // refusal is decided before anything changes.
  // A command changes nothing when it refuses; D lines come only from control(), which
  // runs after this answer is queued.
  const char *refusal = execute(cmd, a, n, id, now);
  if (refusal) {
    send_answer(id, refusal);
  } else {
    last_ok_id = id;
    send_answer(id, "ok");
  }
}

static void frame_byte(char c, uint32_t now) {
  if (c == '\n') {
    bool was_discarding = discarding;
    in_frame = discarding = false;
    if (!was_discarding) {
      if (frame_len && frame[frame_len - 1] == '\r') frame_len--;
      handle_frame(now);
    }
    return;
  }
  if (discarding) return;
  if (frame_len >= FRAME_MAX - 2) {  // with '#' and '\n' the frame would pass 48 bytes
    discarding = true;
    send_answer(-1, "syntax");
    return;
  }
  frame[frame_len++] = c;
}

static void single_byte(char c, uint32_t now) {
  switch (c) {
    case 'a': jog(0, -1, now); break;
    case 'z': jog(0, +1, now); break;
    case 's': jog(1, -1, now); break;
    case 'x': jog(1, +1, now); break;
    case 'd': jog(2, -1, now); break;
    case 'c': jog(2, +1, now); break;
    case '7': stop_all_and_zero(now); break;
    case '?': {
      send_version_fields('I');
      put_char(' ');
      put_u32(now);
      line_send(false);
      break;
    }
    case '#':
      in_frame = true;
      discarding = false;
      frame_len = 0;
      frame_start_ms = now;
      break;
    default: break;  // ignored, as D.9 ignores it
  }
}

static void read_host(uint32_t now) {
  while (Serial.available()) {
    char c = (char)Serial.read();
    last_host_byte_ms = now;
    if (c == '!') {
      in_frame = discarding = false;  // the partial frame is discarded
      emergency_stop(now);
    } else if (in_frame) {
      frame_byte(c, now);
    } else {
      single_byte(c, now);
    }
  }
  if (in_frame && now - frame_start_ms >= FRAME_TIMEOUT_MS) {
    bool was_discarding = discarding;
    in_frame = discarding = false;
    if (!was_discarding) send_answer(-1, "syntax");
  }
}

// ---------------------------------------------------------------------------------------

static uint32_t next_status_ms;

void setup() {
  for (uint8_t i = 0; i < 3; i++) {
    pinMode(ENCODER_PIN[i], INPUT_PULLUP);
    servo[i].attach(SERVO_PIN[i]);
    servo_us(i, 0);
    tendon[i].dir = 1;
    tendon[i].latched = '.';
    tendon[i].id = -1;
  }
  attachInterrupt(0, edge0, CHANGE);  // INT0 is pin 2
  PCintPort::attachInterrupt(ENCODER_PIN[1], edge1, CHANGE);
  PCintPort::attachInterrupt(ENCODER_PIN[2], edge2, CHANGE);
  for (uint8_t i = 0; i < 3; i++) tendon[i].seen = edges[i];
  Serial.begin(9600);
  wdt_enable(WDTO_500MS);  // the AVR's own watchdog: a hung loop resets the board
  // A reset can cut a line short: the host holds its first bytes. An empty line first
  // ends that partial line (noise to the host), so the boot line arrives whole.
  Serial.write('\r');
  Serial.write('\n');
  send_version_fields('B');
  line_send(false);
  uint32_t now = millis();
  last_host_byte_ms = now;
  next_status_ms = now;
}

void loop() {
  wdt_reset();
  uint32_t now = millis();
  uint32_t now_us = micros();
  for (uint8_t i = 0; i < 3; i++) count_edges(i, now, now_us);
  read_host(now);
  if (watchdog_ms && any_moving() && now - last_host_byte_ms >= watchdog_ms) {
    for (uint8_t i = 0; i < 3; i++) end_move(i, R_WATCHDOG, 'w', now);
  }
  for (uint8_t i = 0; i < 3; i++) control(i, now, now_us);
  if ((int32_t)(now - next_status_ms) >= 0) {
    next_status_ms += STATUS_MS;
    if ((int32_t)(now - next_status_ms) > 0) next_status_ms = now + STATUS_MS;
    send_status(now);
  }
  out_pump();
}
