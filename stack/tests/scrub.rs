//! STK-010: radiation upsets in the learned pilot's weights are found by the housekeeping
//! scrub within one pass, fly no command while pending, and are cleared by a reload.

use std::sync::Arc;

use fsw::icd::{InferenceStatus, SensorFrame, MAJOR_FRAME_US};
use stack::{
    FlightStack, LidarScan, Method, RgbdImage, ScrubEvent, SensorInput, SensorPreset, StackConfig,
    StackInit, StackOutput,
};

fn quiet_input(preset: SensorPreset, t_us: u64) -> SensorInput {
    let (w, h) = preset.camera_size();
    let mut frame = SensorFrame {
        stamp_us: t_us,
        ..SensorFrame::default()
    };
    frame.imu.valid = true;
    frame.radiation.valid = true;
    frame.radiation.dose_rate_ugy_s = 0.1;
    SensorInput {
        frame,
        lidar: Arc::new(LidarScan::blank(t_us)),
        lidar_fresh: true,
        camera: Arc::new(RgbdImage::blank(t_us, w, h)),
        camera_fresh: true,
    }
}

/// STK-010: a clean scrub pass finds nothing; after one flipped bit the scrub reports the upset
/// within one pass (`scrub_ticks_per_pass` housekeeping ticks), the pilot flies nothing and
/// reports inference unavailable while it is pending, and the next housekeeping tick reloads the
/// weights from their file, after which a whole pass is clean again.
#[test]
fn stk_010_a_flipped_weight_bit_is_found_within_a_pass_and_reloaded() {
    let preset = SensorPreset::Train;
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/weights");
    let cfg = StackConfig::evaluation(preset, dir);
    let init = StackInit {
        initial_att_q_ib: [1.0, 0.0, 0.0, 0.0],
    };
    let mut stack = FlightStack::new(Method::TaPpo, &cfg, &init).expect("ta-ppo builds");
    let pass = stack
        .scrub_ticks_per_pass()
        .expect("a learned pilot is scrubbed");
    let cycles_per_pass = 20 * pass as u64;
    let mut cycle = 0u64;
    let mut step = |stack: &mut FlightStack| -> StackOutput {
        let t = cycle * u64::from(MAJOR_FRAME_US);
        cycle += 1;
        stack.step(&quiet_input(preset, t), t)
    };
    for _ in 0..cycles_per_pass + 20 {
        let out = step(&mut stack);
        assert_eq!(out.scrub, ScrubEvent::None, "a clean pass finds nothing");
        assert!(!out.weights_upset);
    }
    let flip = stack
        .flip_weight_bit(0x9e37_79b9_7f4a_7c15)
        .expect("a pilot")
        .expect("flipped");
    assert_ne!(flip.before.to_bits(), flip.after.to_bits());
    let detected = (0..cycles_per_pass + 20)
        .map(|k| (k, step(&mut stack)))
        .find(|(_, o)| o.scrub == ScrubEvent::Detected);
    let (_, out) = detected.expect("found within one pass");
    assert!(out.weights_upset);
    assert_eq!(out.policy_status, InferenceStatus::Unavailable as u8);
    let mut reloaded = false;
    for _ in 0..20 {
        let out = step(&mut stack);
        if out.scrub == ScrubEvent::Reloaded {
            assert!(!out.weights_upset, "reloaded weights fly again");
            reloaded = true;
            break;
        }
        assert!(out.weights_upset);
        assert_eq!(out.policy_status, InferenceStatus::Unavailable as u8);
    }
    assert!(reloaded, "the next housekeeping tick reloads the weights");
    for _ in 0..cycles_per_pass + 20 {
        let out = step(&mut stack);
        assert_eq!(
            out.scrub,
            ScrubEvent::None,
            "the reloaded weights are clean"
        );
    }
}

/// STK-010: with the scrub off (`scrub_weights = false`, the campaign's control arm) nothing is
/// digested, so a flipped bit is never reported and the pilot keeps flying.
#[test]
fn stk_010_without_the_scrub_an_upset_goes_unreported() {
    let preset = SensorPreset::Train;
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/weights");
    let mut cfg = StackConfig::evaluation(preset, dir);
    cfg.scrub_weights = false;
    let init = StackInit {
        initial_att_q_ib: [1.0, 0.0, 0.0, 0.0],
    };
    let mut stack = FlightStack::new(Method::TaPpo, &cfg, &init).expect("ta-ppo builds");
    assert_eq!(stack.scrub_ticks_per_pass(), None);
    stack
        .flip_weight_bit(0x9e37_79b9_7f4a_7c15)
        .expect("a pilot")
        .expect("flipped");
    for cycle in 0..200u64 {
        let t = cycle * u64::from(MAJOR_FRAME_US);
        let out = stack.step(&quiet_input(preset, t), t);
        assert_eq!(out.scrub, ScrubEvent::None);
        assert!(!out.weights_upset);
    }
}
