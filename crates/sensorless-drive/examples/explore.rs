//! Scratch.
use sensorless_drive::*;
fn main() {
    let mut cfg = DriveConfig::chbeb2009();
    if let Ok(q) = std::env::var("QW") {
        cfg.ekf.q_speed = q.parse().unwrap();
    }
    if let Ok(q) = std::env::var("QT") {
        cfg.ekf.q_angle = q.parse().unwrap();
    }
    if let Ok(q) = std::env::var("QI") {
        cfg.ekf.q_current = q.parse().unwrap();
    }
    if let Ok(q) = std::env::var("NIS") {
        cfg.monitor.nis_limit = q.parse().unwrap();
    }
    if std::env::var("LIN").is_ok() {
        cfg.plant.magnetics = Magnetics::Linear;
    }
    let every: usize = std::env::var("EVERY").map(|s| s.parse().unwrap()).unwrap_or(40);
    let names: Vec<String> = std::env::args().skip(1).collect();
    for n in names {
        let mut s = Scenario::preset(&n).unwrap();
        if let Ok(m) = std::env::var("MM") {
            let v: Vec<f64> = m.split(',').map(|x| x.parse().unwrap()).collect();
            s.mismatch = Mismatch { rs: v[0], psi_f: v[1], ld: v[2], lq: v[3] };
        }
        if let Ok(r) = std::env::var("RAMP") {
            let r: f64 = r.parse().unwrap();
            s.speed_profile = vec![(0.0, 0.0), (r, 1000.0)];
        }
        let t0 = std::time::Instant::now();
        let tr = run(&cfg, &s).unwrap();
        let sm = &tr.summary;
        println!("{n}: {:.0} ms wall", t0.elapsed().as_secs_f64() * 1e3);
        println!(
            "  conv {:?} initmax {:?} mean {:?} std {:?} speed {:?} err_rms {:?} bias {:?} back {:.3} final {:.1}/{:.1} nis {:?} phase {:?}",
            sm.convergence_time,
            sm.initial_max_error_deg,
            sm.angle_error_mean_deg,
            sm.angle_error_std_deg,
            sm.speed_mean_rpm,
            sm.speed_error_rms_rpm,
            sm.speed_estimate_bias_rpm,
            sm.max_backward_mech_deg,
            sm.final_speed_rpm,
            sm.final_speed_hat_rpm,
            sm.nis_mean,
            sm.final_phase
        );
        for d in &sm.detections {
            println!("  det {:?}", d);
        }
        for f in &sm.faults {
            println!("  fault {:?}", f);
        }
        for r in tr.records.iter().step_by(every) {
            println!(
                "   t {:.3} th {:6.1} err {:7.2} n {:7.1} nhat {:7.1} ref {:6.0} iq {:5.2} id {:5.2} nis {:6.2} {:?}",
                r.t,
                r.theta.to_degrees(),
                r.angle_error.to_degrees(),
                r.speed_rpm,
                r.speed_hat_rpm,
                r.speed_ref_rpm,
                r.i_q,
                r.i_d,
                r.nis,
                r.phase
            );
        }
    }
}
