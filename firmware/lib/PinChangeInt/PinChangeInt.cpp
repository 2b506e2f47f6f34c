// See PinChangeInt.h. Each of the three pin-change vectors compares its port's input
// with the value at the last interrupt and calls the handler of every pin that changed.
#include "PinChangeInt.h"

#include <Arduino.h>
#include <avr/interrupt.h>

namespace {

typedef void (*Handler)(void);

struct Port {
  volatile uint8_t *pin_reg;
  volatile uint8_t *mask_reg;
  uint8_t pcie;
  uint8_t last;
  Handler handlers[8];
};

Port ports[3] = {
    {&PINB, &PCMSK0, _BV(PCIE0), 0, {0}},
    {&PINC, &PCMSK1, _BV(PCIE1), 0, {0}},
    {&PIND, &PCMSK2, _BV(PCIE2), 0, {0}},
};

// The port index (0 = B, 1 = C, 2 = D) and bit of an Uno pin, or -1.
int8_t locate(uint8_t pin, uint8_t *bit) {
  if (pin <= 7) {
    *bit = pin;
    return 2;
  }
  if (pin <= 13) {
    *bit = pin - 8;
    return 0;
  }
  if (pin <= 19) {
    *bit = pin - 14;
    return 1;
  }
  return -1;
}

inline void dispatch(Port &p) {
  uint8_t now = *p.pin_reg;
  uint8_t changed = (now ^ p.last) & *p.mask_reg;
  p.last = now;
  for (uint8_t b = 0; changed; b++, changed >>= 1) {
    if ((changed & 1) && p.handlers[b]) {
      p.handlers[b]();
    }
  }
}

}  // namespace

ISR(PCINT0_vect) { dispatch(ports[0]); }
ISR(PCINT1_vect) { dispatch(ports[1]); }
ISR(PCINT2_vect) { dispatch(ports[2]); }

int8_t PCintPort::attachInterrupt(uint8_t pin, void (*handler)(void), int mode) {
  uint8_t bit;
  int8_t i = locate(pin, &bit);
  if (i < 0 || mode != CHANGE || handler == 0) {
    return -1;
  }
  uint8_t sreg = SREG;
  cli();
  Port &p = ports[i];
  p.handlers[bit] = handler;
  p.last = *p.pin_reg;
  *p.mask_reg |= _BV(bit);
  PCICR |= p.pcie;
  SREG = sreg;
  return 0;
}

void PCintPort::detachInterrupt(uint8_t pin) {
  uint8_t bit;
  int8_t i = locate(pin, &bit);
  if (i < 0) {
    return;
  }
  uint8_t sreg = SREG;
  cli();
  *ports[i].mask_reg &= ~_BV(bit);
  ports[i].handlers[bit] = 0;
  SREG = sreg;
}
