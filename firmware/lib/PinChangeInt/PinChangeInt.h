// A minimal pin-change interrupt library of our own, compatible with the call listing
// D.9 makes of the PinChangeInt library (PCintPort::attachInterrupt(pin, function,
// CHANGE)), for the ATmega328P. PinChangeInt is not packaged in Debian.
//
// Only CHANGE is supported (the listing uses nothing else); RISING and FALLING are
// refused (attachInterrupt returns -1). Pins 0..19 of an Uno: port D (0-7, PCINT2),
// port B (8-13, PCINT0), port C (A0-A5 = 14-19, PCINT1).
#ifndef CABLE_PINCHANGEINT_H
#define CABLE_PINCHANGEINT_H

#include <inttypes.h>

class PCintPort {
 public:
  // Calls `handler` from the interrupt on every change of `pin`. 0 on success.
  static int8_t attachInterrupt(uint8_t pin, void (*handler)(void), int mode);
  static void detachInterrupt(uint8_t pin);
};

#endif
