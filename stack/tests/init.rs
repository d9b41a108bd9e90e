//! Building a stack from what an integrator hands it, and keeping its weights what was loaded
//! (STK-008 .. STK-010). One test binary: each links the whole stack.

use std::sync::Arc;

use fsw::icd::{InferenceStatus, SensorFrame, MAJOR_FRAME_US};
use stack::{
    FlightStack, LidarScan, Method, PilotRuntime, Precision, RgbdImage, ScrubEvent, SensorInput,
    SensorPreset, StackConfig, StackError, StackInit, StackOutput,
};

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

/// STK-009: a weights folder whose manifest records its files' digests (`files`) flies only
/// those files: a calibration or weights file changed after it was written is refused with a
/// typed error naming the file (also for `ta-ppo-fused`, which flies `ta-ppo`'s weights and
/// whose calibration's digest `ta-ppo`'s manifest keeps under its own key), a
/// manifest that is not JSON or whose `files` is not an object naming the weights is refused,
/// and a folder without a manifest is not checked.
#[test]
fn stk_009_files_that_differ_from_their_manifest_are_refused() {
    use stack::MethodError;
    let shipped = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../models/weights"));
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("stk-009");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let m = Method::TaPpo;
    let files = [
        m.weights_path(&dir),
        m.calibration_path(&dir),
        stack::manifest::manifest_path(&dir, m),
    ];
    for f in &files {
        let name = f.file_name().expect("a file name");
        std::fs::copy(shipped.join(name), f).expect("copied");
    }
    let cfg = StackConfig::evaluation(SensorPreset::Train, &dir);
    let init = StackInit {
        initial_att_q_ib: [1.0, 0.0, 0.0, 0.0],
    };
    let build = || FlightStack::new(m, &cfg, &init).map(|_| ());
    assert!(build().is_ok(), "the shipped files match their manifest");
    let originals: Vec<Vec<u8>> = files
        .iter()
        .map(|f| std::fs::read(f).expect("read"))
        .collect();
    // A calibration still valid, one letter of its provenance changed.
    let cal = String::from_utf8(originals[1].clone()).expect("utf-8");
    std::fs::write(&files[1], cal.replacen("aeronav", "aeronaV", 1)).expect("edit");
    match build() {
        Err(StackError::Method(MethodError::DigestMismatch { path, .. })) => {
            assert!(path.ends_with("ta-ppo.calibration.json"), "{path}")
        }
        other => panic!("an edited calibration: {other:?}"),
    }
    std::fs::write(&files[1], &originals[1]).expect("restore");
    // The weights with the last byte of the last value changed (still a finite f32).
    let mut w = originals[0].clone();
    let last = w.len() - 1;
    w[last] ^= 0x01;
    std::fs::write(&files[0], &w).expect("edit");
    match build() {
        Err(StackError::Method(MethodError::DigestMismatch { path, .. })) => {
            assert!(path.ends_with("ta-ppo.safetensors"), "{path}")
        }
        other => panic!("edited weights: {other:?}"),
    }
    std::fs::write(&files[0], &originals[0]).expect("restore");
    // ta-ppo-fused flies ta-ppo's weights: they are checked against ta-ppo's manifest.
    std::fs::copy(
        shipped.join("ta-ppo-fused.calibration.json"),
        Method::TaPpoFused.calibration_path(&dir),
    )
    .expect("copied");
    let fused = || FlightStack::new(Method::TaPpoFused, &cfg, &init).map(|_| ());
    assert!(
        fused().is_ok(),
        "the fused method flies the shipped weights"
    );
    std::fs::write(&files[0], &w).expect("edit");
    assert!(
        matches!(
            fused(),
            Err(StackError::Method(MethodError::DigestMismatch { .. }))
        ),
        "the fused method's weights are checked too"
    );
    std::fs::write(&files[0], &originals[0]).expect("restore");
    // Its calibration's digest is kept in ta-ppo's manifest under its own key, written by
    // record_files and checked at build.
    let fused_cal = Method::TaPpoFused.calibration_path(&dir);
    let key = stack::manifest::calibration_key(Method::TaPpoFused);
    assert_eq!(key, "ta-ppo-fused.calibration_fnv1a64");
    // Without its digest in ta-ppo's manifest (ta-ppo's weights written after it was
    // calibrated), the fused calibration is refused, not flown unchecked.
    let mut unrecorded: serde_json::Value =
        serde_json::from_slice(&originals[2]).expect("the shipped manifest is JSON");
    let dropped = unrecorded["files"]
        .as_object_mut()
        .and_then(|f| f.remove(&key));
    assert!(
        dropped.is_some(),
        "the shipped manifest records the fused calibration"
    );
    std::fs::write(&files[2], unrecorded.to_string()).expect("edit manifest");
    match fused() {
        Err(StackError::Method(MethodError::CalibrationInvalid { path, .. })) => {
            assert!(path.ends_with("ta-ppo-fused.calibration.json"), "{path}")
        }
        other => panic!("an unrecorded fused calibration: {other:?}"),
    }
    assert!(stack::manifest::record_files(Method::TaPpoFused, &dir).expect("recorded"));
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&files[2]).expect("read")).expect("json");
    let orig_doc: serde_json::Value =
        serde_json::from_slice(&originals[2]).expect("the shipped manifest is JSON");
    assert_eq!(
        doc["files"]["weights_fnv1a64"],
        orig_doc["files"]["weights_fnv1a64"]
    );
    assert_eq!(
        doc["files"][&key].as_str(),
        Some(
            stack::manifest::file_digest(&fused_cal)
                .expect("digest")
                .as_str()
        )
    );
    assert!(fused().is_ok());
    let text = std::fs::read_to_string(&fused_cal).expect("read");
    std::fs::write(&fused_cal, text.replacen("aeronav", "aeronaV", 1)).expect("edit");
    match fused() {
        Err(StackError::Method(MethodError::DigestMismatch { path, .. })) => {
            assert!(path.ends_with("ta-ppo-fused.calibration.json"), "{path}")
        }
        other => panic!("an edited fused calibration: {other:?}"),
    }
    std::fs::write(&fused_cal, text).expect("restore");
    std::fs::write(&files[2], &originals[2]).expect("restore");
    // A `files` that is not an object naming the weights does not switch the check off.
    let manifest = String::from_utf8(originals[2].clone()).expect("utf-8");
    let doc: serde_json::Value = serde_json::from_str(&manifest).expect("json");
    for bad in [
        serde_json::json!(null),
        serde_json::json!([]),
        serde_json::json!({}),
    ] {
        let mut d = doc.clone();
        d["files"] = bad.clone();
        std::fs::write(&files[2], d.to_string()).expect("edit manifest");
        assert!(
            matches!(
                build(),
                Err(StackError::Method(MethodError::ManifestUnreadable { .. }))
            ),
            "files = {bad}"
        );
    }
    std::fs::write(&files[2], "{ not json").expect("damage");
    assert!(matches!(
        build(),
        Err(StackError::Method(MethodError::ManifestUnreadable { .. }))
    ));
    std::fs::remove_file(&files[2]).expect("remove");
    assert!(build().is_ok(), "without a manifest nothing is checked");
    let _ = std::fs::remove_dir_all(&dir);
}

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

/// `method`'s stack on the shipped weights, at rest, its weights scrubbed or not.
fn shipped_stack(method: Method, preset: SensorPreset, scrub_weights: bool) -> FlightStack {
    shipped_stack_on(method, preset, scrub_weights, false)
}

/// [`shipped_stack`], the ViT agents on the fixed-memory runtime if `fixed_memory`.
fn shipped_stack_on(
    method: Method,
    preset: SensorPreset,
    scrub_weights: bool,
    fixed_memory: bool,
) -> FlightStack {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/weights");
    let mut cfg = StackConfig::evaluation(preset, dir);
    cfg.scrub_weights = scrub_weights;
    if fixed_memory {
        cfg.pilot_runtime = PilotRuntime::FixedMemory(Precision::F32);
    }
    let init = StackInit {
        initial_att_q_ib: [1.0, 0.0, 0.0, 0.0],
    };
    FlightStack::new(method, &cfg, &init)
        .unwrap_or_else(|e| panic!("{} builds: {e}", method.name()))
}

/// STK-010: a clean scrub pass finds nothing; after one flipped bit the scrub reports the upset
/// within one pass (`scrub_ticks_per_pass` housekeeping ticks), the pilot flies nothing and
/// reports inference unavailable while it is pending, and the next housekeeping tick reloads the
/// weights from their file, after which a whole pass is clean again. STK-011: the same on the
/// fixed-memory runtime, whose own buffers the scrub digests and the upset hits, and which the
/// reload rebuilds.
#[test]
fn stk_010_a_flipped_weight_bit_is_found_within_a_pass_and_reloaded() {
    for fixed_memory in [false, true] {
        flipped_bit_found_and_reloaded(fixed_memory);
    }
}

fn flipped_bit_found_and_reloaded(fixed_memory: bool) {
    let preset = SensorPreset::Train;
    let mut stack = shipped_stack_on(Method::TaPpo, preset, true, fixed_memory);
    assert_eq!(stack.pilot_in_fixed_memory(), Some(fixed_memory));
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
    assert_eq!(
        flip.tensor.ends_with("_packed"),
        fixed_memory && flip.tensor.contains("weight")
    );
    let detected = (0..cycles_per_pass + 20)
        .map(|k| (k, step(&mut stack)))
        .find(|(_, o)| o.scrub == ScrubEvent::Detected);
    let (_, out) = detected.expect("found within one pass");
    // Housekeeping runs last in the frame: this frame flew, the next ones fly nothing.
    assert!(out.weights_upset);
    let mut reloaded = false;
    for _ in 0..20 {
        let out = step(&mut stack);
        assert_eq!(out.policy_status, InferenceStatus::Unavailable as u8);
        if out.scrub == ScrubEvent::Reloaded {
            assert!(!out.weights_upset, "reloaded weights fly again");
            reloaded = true;
            break;
        }
        assert!(out.weights_upset);
    }
    assert!(reloaded, "the next housekeeping tick reloads the weights");
    assert_eq!(step(&mut stack).policy_status, InferenceStatus::Ok as u8);
    assert_eq!(stack.pilot_in_fixed_memory(), Some(fixed_memory));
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
    let mut stack = shipped_stack(Method::TaPpo, preset, false);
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

/// STK-010: SAC-CNN's scrub and its upsets cover what its decision reads, the encoder and the
/// actor, and none of the critics or target networks that only train.
#[test]
fn stk_010_sac_scrub_covers_the_flown_networks_only() {
    let preset = SensorPreset::Train;
    let mut stack = shipped_stack(Method::SacCnn, preset, true);
    assert!(stack.scrub_ticks_per_pass().is_some());
    let mut rng = models::rng::SplitMix64::new(10);
    let mut seen = std::collections::BTreeSet::new();
    for _ in 0..200 {
        let f = stack
            .flip_weight_bit(rng.next_u64())
            .expect("a pilot")
            .expect("flipped");
        let name = f.tensor.trim_end_matches('ᵀ');
        assert!(
            name.starts_with("cnn.") || name.starts_with("sac.actor."),
            "{}",
            f.tensor
        );
        seen.insert(name.split('.').take(2).collect::<Vec<_>>().join("."));
    }
    assert!(seen.iter().any(|s| s.starts_with("cnn.")), "{seen:?}");
    assert!(seen.iter().any(|s| s.starts_with("sac.actor")), "{seen:?}");
}

/// STK-011: with `PilotRuntime::FixedMemory` a ViT agent flies the fixed-memory runtime and
/// commands what the candle runtime commands, within 1e-5, cycle by cycle on the same inputs; a
/// CNN agent keeps the candle runtime.
#[test]
fn stk_011_the_fixed_memory_pilot_commands_what_the_candle_pilot_does() {
    let preset = SensorPreset::Train;
    let mut candle = shipped_stack_on(Method::TaPpo, preset, true, false);
    let mut fixed = shipped_stack_on(Method::TaPpo, preset, true, true);
    assert_eq!(fixed.pilot_in_fixed_memory(), Some(true));
    let mut worst = 0.0f32;
    for cycle in 0..60u64 {
        let t = cycle * u64::from(MAJOR_FRAME_US);
        let (a, b) = (
            candle.step(&quiet_input(preset, t), t),
            fixed.step(&quiet_input(preset, t), t),
        );
        assert_eq!(a.mode, b.mode, "cycle {cycle}");
        for (x, y) in a.command.to_array().iter().zip(b.command.to_array()) {
            worst = worst.max((x - y).abs());
        }
    }
    assert!(worst <= 1e-5, "largest command difference {worst:e}");
    let cnn = shipped_stack_on(Method::PpoCnn, preset, true, true);
    assert_eq!(cnn.pilot_in_fixed_memory(), Some(false));
}
