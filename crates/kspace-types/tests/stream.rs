//! The streaming interface's robot side never exceeds Franka's velocity,
//! acceleration and jerk limits at 1 kHz, whatever targets arrive.

use kspace_types::{JointLimits, StreamConfig, VelocityStream};
use proptest::prelude::*;

/// libfranka's rate-limiter values for the Panda's joints 1..7.
const V: [f64; 7] = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];
const A: [f64; 7] = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];
const J: [f64; 7] = [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10_000.0, 10_000.0];

fn franka() -> JointLimits {
    JointLimits::new(V.to_vec(), A.to_vec(), J.to_vec()).expect("libfranka's limits are valid")
}

/// A target (fractions of each joint's limit, some beyond it or NaN) and
/// how many 1 ms ticks it is held.
fn segment() -> impl Strategy<Value = (Vec<f64>, usize)> {
    (
        prop::collection::vec(
            prop_oneof![
                8 => -1.0..1.0_f64,
                1 => Just(f64::NAN),
                1 => -3.0..3.0_f64,
            ],
            7,
        ),
        1usize..250,
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn random_targets_never_exceed_the_limits(segments in prop::collection::vec(segment(), 1..12)) {
        let mut s = VelocityStream::new(franka(), StreamConfig::default()).expect("valid");
        let dt = 0.001;
        let (mut last_v, mut last_a) = (vec![0.0; 7], vec![0.0; 7]);
        for (fractions, ticks) in segments {
            let target: Vec<f64> = fractions.iter().zip(V).map(|(f, v)| f * v).collect();
            // Refused targets (NaN, over the limit) must leave a zero target.
            if s.set_target(&target).is_err() {
                prop_assert!(s.target().iter().all(|t| *t == 0.0));
            }
            for _ in 0..ticks {
                let v = s.tick(dt).to_vec();
                for j in 0..7 {
                    prop_assert!(v[j].is_finite());
                    prop_assert!(v[j].abs() <= V[j] + 1e-9, "velocity {} of joint {j}", v[j]);
                    let a = (v[j] - last_v[j]) / dt;
                    prop_assert!(a.abs() <= A[j] * (1.0 + 1e-6), "acceleration {a} of joint {j}");
                    let jerk = (a - last_a[j]) / dt;
                    prop_assert!(jerk.abs() <= J[j] * (1.0 + 1e-6), "jerk {jerk} of joint {j}");
                    last_a[j] = a;
                }
                last_v = v;
            }
        }
        // With no fresh target the watchdog brings every joint to rest.
        for _ in 0..2_000 {
            s.tick(dt);
        }
        prop_assert!(s.at_rest(), "{:?}", s.velocity());
    }
}
