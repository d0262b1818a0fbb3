//! Initial rotor position of a stopped PMSM from voltage pulse tests: angle modulo 180 degrees from short pulses (saliency) and magnet polarity from long saturating pulses; no_std.
#![no_std]
