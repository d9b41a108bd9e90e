//! TRN-079: the training log's TensorBoard event file. The rows below are written by
//! `report::write_log` into the committed fixture `python/aeronav/tests/data/training-log/`, which
//! the Python suite reads back with TensorBoard's own reader (`test_tensorboard.py`); this test
//! checks the writer still produces those exact bytes. After a deliberate format change:
//! `AERONAV_BLESS=1 cargo test -p aeronav-train --test tensorboard`.

use std::path::{Path, PathBuf};

use train::ppo::LogRow;
use train::report::write_log;
use train::tensorboard::{event_file, events_path, ppo_events};

fn row(k: u64) -> LogRow {
    let f = k as f32;
    LogRow {
        timesteps: 256 * (k + 1),
        episodes: k,
        // No finished episode in the first row: NaN, which the event file leaves out.
        mean_reward_20: if k == 0 { f32::NAN } else { -120.5 + 10.0 * f },
        success_rate_20: if k == 0 { f32::NAN } else { 0.05 * f },
        policy_loss: -0.01 * f,
        value_loss: 3.5 - f,
        entropy: 8.25,
        approx_kl: 0.002 + 0.001 * f,
        clip_fraction: 0.1,
        steps_per_s: 2500.0 + f,
        kl_to_start: 0.0001 * f,
        explained_variance: 0.4,
        action_std: 0.3,
        grad_norm: 2.9,
        grad_encoder: 0.0,
        grad_actor: 1.5,
        grad_critic: 2.5,
        encoder_grad_value: f32::NAN,
        encoder_grad_policy: f32::NAN,
        reward_scale: 12.0,
        rollout_s: 0.05,
        update_s: 0.06 + 0.01 * f,
    }
}

fn fixture_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../python/aeronav/tests/data/training-log")
}

/// TRN-079: `write_log` writes the CSV and, beside it, an event file whose bytes are
/// `event_file(ppo_events(rows))`: the committed fixture that TensorBoard's reader reads in the
/// Python suite; a rewrite from the same rows is byte-identical.
#[test]
fn trn_079_the_training_log_has_a_tensorboard_event_file() {
    let rows: Vec<LogRow> = (0..3).map(row).collect();
    let tmp = std::env::temp_dir().join(format!("aeronav-tb-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let csv = tmp.join("ta-ppo-seed1.csv");
    write_log(&csv, &rows).expect("log written");
    let written = std::fs::read(events_path(&csv)).expect("event file beside the CSV");
    assert_eq!(written, event_file(&ppo_events(&rows)));
    assert!(events_path(&csv).ends_with("tensorboard/ta-ppo-seed1/events.out.tfevents.aeronav"));
    write_log(&csv, &rows).expect("rewritten");
    assert_eq!(std::fs::read(events_path(&csv)).expect("read"), written);

    let dir = fixture_dir();
    let fixture_csv = dir.join("ta-ppo-seed1.csv");
    if std::env::var_os("AERONAV_BLESS").is_some() {
        write_log(&fixture_csv, &rows).expect("fixture written");
    }
    assert_eq!(
        std::fs::read(events_path(&fixture_csv)).expect("committed fixture"),
        written,
        "the writer's bytes changed: bless the fixture if that was meant"
    );
    assert_eq!(
        std::fs::read_to_string(&fixture_csv).expect("committed CSV"),
        std::fs::read_to_string(&csv).expect("CSV")
    );
    let _ = std::fs::remove_dir_all(&tmp);
}

/// TRN-079: the SAC log gets its event file too: one event per row at its timesteps, absent
/// values (no episode finished yet) left out, the clock the rows' own rate.
#[test]
fn trn_079_the_sac_log_has_a_tensorboard_event_file() {
    use train::sac::LogRow as SacRow;
    let rows = [
        SacRow {
            timesteps: 100,
            episodes: 0,
            mean_reward_20: None,
            success_rate_20: None,
            policy_loss: Some(1.5),
            value_loss: Some(4.0),
            entropy: Some(-2.0),
            steps_per_s: 50.0,
        },
        SacRow {
            timesteps: 300,
            episodes: 1,
            mean_reward_20: Some(-80.0),
            success_rate_20: Some(0.0),
            policy_loss: Some(1.25),
            value_loss: Some(3.0),
            entropy: Some(-2.5),
            steps_per_s: 100.0,
        },
    ];
    let events = train::tensorboard::sac_events(&rows);
    assert_eq!(events.len(), 2);
    assert_eq!((events[0].step, events[1].step), (100, 300));
    assert_eq!((events[0].wall_s, events[1].wall_s), (2.0, 4.0));
    assert!(events[0].values.contains(&("sac/value_loss".into(), 4.0)));
    let tmp = std::env::temp_dir().join(format!("aeronav-tb-sac-{}", std::process::id()));
    let csv = tmp.join("sac-cnn-seed1.csv");
    std::fs::create_dir_all(&tmp).expect("tmp");
    train::sac::job::write_csv(&csv, &rows).expect("written");
    let bytes = std::fs::read(events_path(&csv)).expect("event file");
    assert_eq!(bytes, event_file(&events));
    // The NaN mean reward of the first row is not in the file; the second row's is.
    let tag = b"sac/mean_reward_20";
    let hits = bytes.windows(tag.len()).filter(|w| w == tag).count();
    assert_eq!(hits, 1);
    let _ = std::fs::remove_dir_all(&tmp);
}
