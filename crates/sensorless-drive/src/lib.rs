//! Sensorless salient-PMSM drive: EKF process model, start-up state machine (pulse detection, EKF seeding, closed loop), scenarios and the benchmarked control step.
