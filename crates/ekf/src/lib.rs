#![doc = include_str!("../README.md")]
#![cfg_attr(not(feature = "std"), no_std)]

mod consistency;
#[cfg(feature = "faer")]
pub mod dynamic;
mod error;
mod filter;
mod linalg;
mod model;
mod uncertainty;

pub use consistency::{NisMonitor, NisStatus, chi_square_quantile, normal_quantile};
pub use error::{Error, Quantity};
pub use filter::{CovarianceForm, Ekf, Gated, Innovation};
pub use model::{
    Entry, JacobianCheck, MeasurementModel, Pattern, ProcessModel, check_measurement_jacobian,
    check_process_jacobian, numerical_measurement_jacobian, numerical_process_jacobian,
};
