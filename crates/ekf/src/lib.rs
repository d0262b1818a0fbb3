//! Extended Kalman filter generic over state, input and measurement dimensions (const generics, no heap, no_std), with Joseph/standard covariance updates, NIS monitoring and an optional faer dynamic-size backend.
#![no_std]
