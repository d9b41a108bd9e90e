//! Building a stack from what an integrator hands it (STK-008).

use stack::{FlightStack, Method, SensorPreset, StackConfig, StackError, StackInit};

/// STK-008: the attitude handed over at release must be a unit quaternion: (2, 0, 0, 0), zero
/// and NaN are typed errors naming the quaternion, not silently the identity; a unit one builds.
#[test]
fn stk_008_a_non_unit_initial_attitude_is_refused() {
    let cfg = StackConfig::evaluation(SensorPreset::Train, "models/weights");
    for q in [[2.0, 0.0, 0.0, 0.0], [0.0; 4], [f32::NAN, 0.0, 0.0, 1.0]] {
        let init = StackInit {
            initial_att_q_ib: q,
        };
        match FlightStack::new(Method::Mpc, &cfg, &init) {
            Err(StackError::BadInitialAttitude(got)) => {
                assert_eq!(got.map(f32::to_bits), q.map(f32::to_bits))
            }
            other => panic!("{q:?}: {other:?}"),
        }
    }
    let unit = StackInit {
        initial_att_q_ib: [0.5, 0.5, 0.5, 0.5],
    };
    assert!(FlightStack::new(Method::Mpc, &cfg, &unit).is_ok());
}
