//! Models of a salient-pole permanent magnet synchronous motor (PMSM) and its drive hardware.
//!
//! This is the bottom layer of the workspace: every estimator and controller is tested against it.
//!
//! - [`frames`]: abc, αβ, dq types and the amplitude-invariant Clarke/Park transforms.
//! - [`params`]: validated motor and inverter parameters, and the built-in Table III motor.
//! - [`error`]: [`FieldError`], the one error shape for a rejected setting that every crate of the
//!   workspace returns.
//! - [`dq`], [`alpha_beta`], [`abc`]: the electrical model in three formulations that check each other.
//! - [`magnetics`]: flux–current maps (linear, d-axis saturation with magnet bias, cross-saturation,
//!   user-supplied).
//! - [`mechanics`]: rotor dynamics and load torque.
//! - [`inverter`]: switch states, floating-neutral phase voltages, averaged and switching PWM.
//! - [`sensor`] and [`rng`]: current sensors with seeded noise and ADC quantization.
//! - [`integrate`] and [`sim`]: fixed-step RK4 and the plant simulator (locked, fixed-speed or free rotor).
//!
//! All models are generic over [`Real`] (`f32` or `f64`) and the crate is `no_std` without its
//! default `std` feature (enable `libm` then).
#![cfg_attr(not(feature = "std"), no_std)]

pub mod abc;
pub mod alpha_beta;
pub mod dq;
pub mod error;
pub mod frames;
pub mod integrate;
pub mod inverter;
pub mod magnetics;
pub mod mechanics;
pub mod params;
mod real;
pub mod rng;
pub mod sensor;
pub mod series;
pub mod sim;

pub use error::{FieldError, FieldPath};
pub use real::Real;

// The README's examples run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
