//! `hal_panda::check_motion` (what `robot check --motion` runs) on the
//! simulated Panda: out and back, at rest at the end.

use hal_panda::check_motion;
use kspace_sim::panda::{SimConfig, SimPanda};

#[test]
fn the_check_motion_goes_out_and_back_and_ends_at_rest() {
    let mut sim = SimPanda::new(SimConfig::default()).expect("valid");
    let q0 = sim.ground_truth().moving_q_rad;
    let check = check_motion(&mut sim, 0.1, 0.5).expect("moves");
    assert_eq!(check.n_periods, 20);
    let gt = sim.ground_truth();
    assert!(gt.moving_qdot_rad_s.iter().all(|v| *v == 0.0));
    for (a, b) in gt.moving_q_rad.iter().zip(&q0) {
        assert!((a - b).abs() < 0.01, "{a} vs {b}");
    }
    assert!(gt.t_secs >= 1.0);
}
