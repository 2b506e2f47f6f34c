// A sketch of our own that behaves as the thesis' listing D.9 does, on the wire and at
// the pins (see PROVENANCE.md: written from the listing and the thesis text used as a
// specification; the listing itself is not in this repository).
//
// Pins (Arduino Uno numbering): encoders on 2 (INT0), 4 and 7 (pin-change
// interrupts), counted on every edge; continuous-rotation servos on 3, 5 and 6.
// Serial at 9600 baud. One byte per command: 'z' 'x' 'c' wind (shorten) tendons 1 2 3
// for one blocking 200 ms move, 'a' 's' 'd' unwind them, '7' stops the servos and zeroes
// the counters; every other byte is read and ignored. After every pass of the loop the
// three counters are printed as "c1 c2 c3 " followed by CRLF.

#include <Arduino.h>
#include <PinChangeInt.h>
#include <Servo.h>

// The three counters: 16-bit signed, incremented on every encoder edge whichever way
// the tendon turns (they wrap past 32767). The loop reads them without masking
// interrupts, as the listing does, so a torn read is possible.
static volatile int count1 = 0;
static volatile int count2 = 0;
static volatile int count3 = 0;

// One move: the servo runs this long in a blocking delay (ms).
static const int MOVE_MS = 200;

// The trimmed stop of each servo and the values that turn it each way (Servo::write
// degrees). The listing's active values are those of the middle section; see
// PROVENANCE.md for the distal alternative it leaves commented out.
static const int STOP[3] = {94, 91, 93};
static const int WIND[3] = {91, 87, 90};
static const int UNWIND[3] = {97, 94, 96};

static const uint8_t ENCODER_PIN[3] = {2, 4, 7};
static const uint8_t SERVO_PIN[3] = {3, 5, 6};

static Servo servo[3];

static void edge1() { count1++; }
static void edge2() { count2++; }
static void edge3() { count3++; }

static void stop_all() {
  for (uint8_t i = 0; i < 3; i++) {
    servo[i].write(STOP[i]);
  }
}

// Runs servo `i` at `value` for one move, then stops it.
static void move(uint8_t i, int value) {
  servo[i].write(value);
  delay(MOVE_MS);
  servo[i].write(STOP[i]);
}

void setup() {
  for (uint8_t i = 0; i < 3; i++) {
    pinMode(ENCODER_PIN[i], INPUT);
    digitalWrite(ENCODER_PIN[i], HIGH);  // pull-up
  }
  for (uint8_t i = 0; i < 3; i++) {
    servo[i].attach(SERVO_PIN[i]);
  }
  PCintPort::attachInterrupt(ENCODER_PIN[1], edge2, CHANGE);
  PCintPort::attachInterrupt(ENCODER_PIN[2], edge3, CHANGE);
  attachInterrupt(0, edge1, CHANGE);  // INT0 is pin 2
  Serial.begin(9600);
}

void loop() {
  stop_all();
  if (Serial.available()) {
    byte command = Serial.read();
    switch (command) {
      case 'a': move(0, UNWIND[0]); break;
      case 'z': move(0, WIND[0]); break;
      case 's': move(1, UNWIND[1]); break;
      case 'x': move(1, WIND[1]); break;
      case 'd': move(2, UNWIND[2]); break;
      case 'c': move(2, WIND[2]); break;
      case '7':
        stop_all();
        count1 = 0;
        count2 = 0;
        count3 = 0;
        break;
      default: break;  // ignored
    }
  }
  Serial.print(count1);
  Serial.print(" ");
  Serial.print(count2);
  Serial.print(" ");
  Serial.print(count3);
  Serial.println(" ");
}
