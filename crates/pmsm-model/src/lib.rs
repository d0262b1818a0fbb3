//! Models of a salient-pole permanent magnet synchronous motor (PMSM) and its drive hardware.
//!
//! This is the bottom layer of the workspace: everything else is tested against it.
//!
//! - [`frames`]: abc, αβ, dq types and the amplitude-invariant Clarke/Park transforms.
//! - [`params`]: validated motor and inverter parameters, and the built-in Table III motor.
//!
//! All models are generic over [`Real`] (`f32` or `f64`) and the crate is `no_std` without its
//! default `std` feature (enable `libm` then).
#![cfg_attr(not(feature = "std"), no_std)]

pub mod frames;
pub mod params;
mod real;

pub use real::Real;
