//! Command-line program for the sensorless PMSM drive.

fn main() {}
