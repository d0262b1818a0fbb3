//! The scalar type every model is generic over.
//!
//! `f32` for microcontrollers, `f64` for simulation and tests. The trait adds to [`num_traits::Float`]
//! only what the models need: literal conversion without `unwrap` on the hot path.

use core::fmt::{Debug, Display};
use num_traits::{Float, FloatConst};

/// A real scalar (`f32` or `f64`) usable by all models of this crate.
///
/// ```
/// use pmsm_model::Real;
/// fn half<T: Real>(x: T) -> T { x * T::of(0.5) }
/// assert_eq!(half(3.0_f32), 1.5);
/// ```
pub trait Real: Float + FloatConst + Debug + Display + Default + Send + Sync + 'static {
    /// Converts an `f64` literal or parameter into this type (rounding for `f32`).
    fn of(x: f64) -> Self;
    /// Converts this value to `f64` (exact for both `f32` and `f64`).
    fn to_f64(self) -> f64;
}

impl Real for f32 {
    #[inline(always)]
    fn of(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
}

impl Real for f64 {
    #[inline(always)]
    fn of(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
}
