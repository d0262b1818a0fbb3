//! Field-oriented control for salient PMSMs: PI with anti-windup, decoupled dq current loop, speed loop, MTPA, SVPWM; no_std, f32/f64, no allocation.
#![no_std]
