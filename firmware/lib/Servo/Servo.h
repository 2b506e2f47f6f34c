// A minimal Servo library of our own, compatible with the part of Arduino's Servo API
// that listing D.9 uses (attach, write), for the ATmega328P. Debian's arduino-core-avr
// does not ship the Servo library.
//
// Like Arduino's, it drives up to 12 pins from Timer1: one pulse after the other, each
// `544 + angle * (2400 - 544) / 180` microseconds for write(angle), in a 20 ms frame.
#ifndef CABLE_SERVO_H
#define CABLE_SERVO_H

#include <inttypes.h>

class Servo {
 public:
  Servo();
  // Starts pulses on `pin` (at 1500 us until the first write). Returns the channel, or
  // 255 when all 12 are taken.
  uint8_t attach(int pin);
  // Degrees 0..180 (clamped); values of 544 and more are microseconds, as in Arduino's.
  void write(int value);
  void writeMicroseconds(int us);
  int readMicroseconds() const;

 private:
  uint8_t channel_;
};

#endif
