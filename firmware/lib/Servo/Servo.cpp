// See Servo.h. Timer1 runs free at 2 MHz (prescaler 8 at 16 MHz: 0.5 us per tick); its
// compare-A interrupt walks the channels: raise a pin, schedule its fall after its
// width, then the next channel, and after the last one wait out the rest of the frame.
#include "Servo.h"

#include <Arduino.h>
#include <avr/interrupt.h>

namespace {

const uint8_t MAX_CHANNELS = 12;
const int MIN_US = 544;
const int MAX_US = 2400;
const uint16_t FRAME_TICKS = 40000;  // 20 ms
const uint16_t TICKS_PER_US = 2;

struct Channel {
  volatile uint8_t *port;
  uint8_t mask;
  volatile uint16_t ticks;
};

Channel channels[MAX_CHANNELS];
uint8_t used = 0;
int8_t current = -1;        // the channel whose pulse is high, -1 between frames
uint16_t frame_ticks = 0;   // ticks spent in this frame so far

void start_timer() {
  TCCR1A = 0;
  TCCR1B = _BV(CS11);  // prescaler 8
  OCR1A = TCNT1 + 100;
  TIFR1 = _BV(OCF1A);
  TIMSK1 |= _BV(OCIE1A);
}

}  // namespace

ISR(TIMER1_COMPA_vect) {
  if (current >= 0) {
    *channels[current].port &= ~channels[current].mask;
  }
  current++;
  if (current < (int8_t)used) {
    uint16_t t = channels[current].ticks;
    *channels[current].port |= channels[current].mask;
    OCR1A += t;
    frame_ticks += t;
  } else {
    uint16_t rest = frame_ticks + 100 < FRAME_TICKS ? FRAME_TICKS - frame_ticks : 100;
    OCR1A += rest;
    frame_ticks = 0;
    current = -1;
  }
}

Servo::Servo() : channel_(255) {}

uint8_t Servo::attach(int pin) {
  if (used >= MAX_CHANNELS) {
    return 255;
  }
  pinMode(pin, OUTPUT);
  digitalWrite(pin, LOW);
  uint8_t sreg = SREG;
  cli();
  channel_ = used;
  channels[used].port = portOutputRegister(digitalPinToPort(pin));
  channels[used].mask = digitalPinToBitMask(pin);
  channels[used].ticks = 1500 * TICKS_PER_US;
  used++;
  if (used == 1) {
    start_timer();
  }
  SREG = sreg;
  return channel_;
}

void Servo::write(int value) {
  if (value < MIN_US) {
    if (value < 0) value = 0;
    if (value > 180) value = 180;
    value = map(value, 0, 180, MIN_US, MAX_US);
  }
  writeMicroseconds(value);
}

void Servo::writeMicroseconds(int us) {
  if (channel_ >= MAX_CHANNELS) {
    return;
  }
  if (us < MIN_US) us = MIN_US;
  if (us > MAX_US) us = MAX_US;
  uint8_t sreg = SREG;
  cli();
  channels[channel_].ticks = (uint16_t)us * TICKS_PER_US;
  SREG = sreg;
}

int Servo::readMicroseconds() const {
  if (channel_ >= MAX_CHANNELS) {
    return 0;
  }
  uint8_t sreg = SREG;
  cli();
  uint16_t t = channels[channel_].ticks;
  SREG = sreg;
  return t / TICKS_PER_US;
}
