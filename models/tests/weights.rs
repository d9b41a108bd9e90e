//! MOD-006: strict safetensors I/O. Every malformed file is a typed error naming the tensor or
//! the offset, never a panic, and a failed load leaves the model untouched.

mod common;

use aeronav_models::config::{AgentConfig, Preset, SacConfig};
use aeronav_models::sac::SacNetworks;
use aeronav_models::weights::{self, WeightsError};
use aeronav_models::{Agent, ModelError};
use candle_core::Device;
use common::{input, vec_f32};
use proptest::prelude::*;

fn small() -> Agent {
    Agent::new(&AgentConfig::ta_ppo(Preset::Small), 31).unwrap()
}

fn err(r: aeronav_models::Result<()>) -> WeightsError {
    match r {
        Err(ModelError::Weights(e)) => e,
        other => panic!("expected a weights error, got {other:?}"),
    }
}

/// Rewrites the JSON header of a file with `edit`, keeping the data section.
fn edit_header(
    bytes: &[u8],
    edit: impl FnOnce(&mut serde_json::Map<String, serde_json::Value>),
) -> Vec<u8> {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut h: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    edit(&mut h);
    let head = serde_json::Value::Object(h).to_string().into_bytes();
    let mut out = (head.len() as u64).to_le_bytes().to_vec();
    out.extend(head);
    out.extend_from_slice(&bytes[8 + n..]);
    out
}

fn z_of(agent: &Agent) -> Vec<f32> {
    let (grid, cam, ..) = agent.encoder.input_shape();
    vec_f32(&agent.encoder.forward(&input(grid, cam, 1, 1)).unwrap())
}

#[test]
fn mod_006_round_trip_is_bit_exact_and_readable_by_candle() {
    let a = small();
    let bytes = a.to_bytes().unwrap();
    let mut b = Agent::new(a.config(), 999).unwrap();
    assert_ne!(z_of(&a), z_of(&b));
    b.load_bytes_into(&bytes).unwrap();
    assert_eq!(z_of(&a), z_of(&b));
    let c = Agent::from_bytes(&bytes).unwrap();
    assert_eq!(z_of(&a), z_of(&c));
    // An independent reader (candle's safetensors crate) agrees on every tensor.
    let theirs = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu).unwrap();
    assert_eq!(theirs.len(), a.store().vars().len());
    for (name, var) in a.store().vars() {
        assert_eq!(vec_f32(&theirs[name]), vec_f32(var.as_tensor()), "{name}");
    }
    // Through the file system too.
    let path =
        std::env::temp_dir().join(format!("aeronav_models_{}.safetensors", std::process::id()));
    a.save(&path).unwrap();
    let d = Agent::load(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert_eq!(z_of(&a), z_of(&d));
}

#[test]
fn mod_006_wrong_preset_or_ablation_or_kind_is_rejected() {
    let paper_like = Agent::new(&AgentConfig::without_lstm(Preset::Small), 1).unwrap();
    let mut a = small();
    let before = z_of(&a);
    assert!(matches!(
        err(a.load_bytes_into(&paper_like.to_bytes().unwrap())),
        WeightsError::ConfigMismatch { .. }
    ));
    // A small-preset file cannot load into a paper-preset agent (and nothing is built from it).
    let mut paper = Agent::new_inference(&AgentConfig::ta_ppo(Preset::Paper), 1).unwrap();
    match err(paper.load_bytes_into(&a.to_bytes().unwrap())) {
        WeightsError::ConfigMismatch { expected, found } => {
            assert!(expected.contains("\"paper\"") && found.contains("\"small\""));
        }
        e => panic!("{e:?}"),
    }
    let sac = SacNetworks::new(&SacConfig::new(Preset::Small), 1).unwrap();
    assert_eq!(
        err(a.load_bytes_into(&sac.to_bytes().unwrap())),
        WeightsError::WrongKind {
            expected: "agent".into(),
            found: "sac".into()
        }
    );
    assert_eq!(before, z_of(&a), "failed loads change nothing");
}

#[test]
fn mod_006_missing_extra_wrong_shape_wrong_dtype_name_the_tensor() {
    let mut a = small();
    let good = a.to_bytes().unwrap();
    let name = "vit.layer1.attn.qkv.weight";
    // Missing: drop the entry and its bytes would leave a gap, so drop the last tensor by name.
    let last = a.store().vars().keys().last().unwrap().clone();
    let n = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
    let h: serde_json::Value = serde_json::from_slice(&good[8..8 + n]).unwrap();
    let s = h[&last]["data_offsets"][0].as_u64().unwrap() as usize;
    let mut missing = edit_header(&good, |h| {
        h.remove(&last);
    });
    let n2 = u64::from_le_bytes(missing[..8].try_into().unwrap()) as usize;
    missing.truncate(8 + n2 + s);
    assert_eq!(
        err(a.load_bytes_into(&missing)),
        WeightsError::MissingTensor { name: last.clone() }
    );

    // Extra: a zero-size tensor appended at the end of the data.
    let data_len = good.len() - 8 - n;
    let extra = edit_header(&good, |h| {
        h.insert(
            "vit.bogus".into(),
            serde_json::json!({"dtype": "F32", "shape": [0], "data_offsets": [data_len, data_len]}),
        );
    });
    assert_eq!(
        err(a.load_bytes_into(&extra)),
        WeightsError::UnexpectedTensor {
            name: "vit.bogus".into()
        }
    );

    // Wrong shape with the same element count.
    let reshaped = edit_header(&good, |h| {
        let dims = h[name]["shape"].clone();
        let (r, c) = (dims[0].as_u64().unwrap(), dims[1].as_u64().unwrap());
        h.get_mut(name).unwrap()["shape"] = serde_json::json!([c, r]);
    });
    match err(a.load_bytes_into(&reshaped)) {
        WeightsError::WrongShape {
            name: n,
            expected,
            found,
        } => {
            assert_eq!(n, name);
            assert_eq!(expected, vec![192, 64]);
            assert_eq!(found, vec![64, 192]);
        }
        e => panic!("{e:?}"),
    }

    // Wrong dtype.
    let f16 = edit_header(&good, |h| {
        h.get_mut(name).unwrap()["dtype"] = "F16".into();
    });
    assert_eq!(
        err(a.load_bytes_into(&f16)),
        WeightsError::WrongDtype {
            name: name.into(),
            found: "F16".into()
        }
    );

    // Non-finite weights.
    let mut nan = good.clone();
    let off = 8 + n + h[name]["data_offsets"][0].as_u64().unwrap() as usize + 4 * 5;
    nan[off..off + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    assert_eq!(
        err(a.load_bytes_into(&nan)),
        WeightsError::NonFinite {
            name: name.into(),
            index: 5
        }
    );
}

#[test]
fn mod_006_sac_round_trip_and_invalid_config_in_file() {
    let sac = SacNetworks::new(&SacConfig::new(Preset::Small), 5).unwrap();
    let bytes = sac.to_bytes().unwrap();
    let mut other = SacNetworks::new(&SacConfig::new(Preset::Small), 6).unwrap();
    other.load_bytes_into(&bytes).unwrap();
    for (name, var) in sac.store().vars() {
        assert_eq!(
            vec_f32(var.as_tensor()),
            vec_f32(other.store().vars()[name].as_tensor()),
            "{name}"
        );
    }
    // A file whose config parses but describes an impossible network is a typed error.
    let a = small();
    let bad = edit_header(&a.to_bytes().unwrap(), |h| {
        let meta = h.get_mut("__metadata__").unwrap();
        let cfg = meta[weights::META_CONFIG]
            .as_str()
            .unwrap()
            .replace("\"n_heads\":4", "\"n_heads\":5");
        meta[weights::META_CONFIG] = cfg.into();
    });
    assert!(matches!(
        Agent::from_bytes(&bad),
        Err(ModelError::Config(_))
    ));
}

#[test]
fn mod_006_truncated_garbage_and_bad_offsets_name_the_offset() {
    let mut a = small();
    let good = a.to_bytes().unwrap();
    let n = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
    assert_eq!(
        err(a.load_bytes_into(&good[..5])),
        WeightsError::TooShortForHeaderLength { len: 5 }
    );
    assert!(matches!(
        err(a.load_bytes_into(&good[..8 + n / 2])),
        WeightsError::BadHeaderLength { .. }
    ));
    // Cut inside the data: the last tensor's range now runs past the end of the file.
    match err(a.load_bytes_into(&good[..good.len() - 3])) {
        WeightsError::BadDataRange { name, end, .. } => {
            assert_eq!(&name, a.store().vars().keys().last().unwrap());
            assert_eq!(end, good.len());
        }
        e => panic!("{e:?}"),
    }
    let mut trailing = good.clone();
    trailing.extend_from_slice(&[0; 4]);
    assert_eq!(
        err(a.load_bytes_into(&trailing)),
        WeightsError::TrailingBytes {
            offset: good.len(),
            count: 4
        }
    );
    let mut garbage = good.clone();
    garbage[8] = 0xFF;
    assert!(matches!(
        err(a.load_bytes_into(&garbage)),
        WeightsError::BadHeader { .. }
    ));
    let huge = [0xFFu8; 64];
    assert!(matches!(
        err(a.load_bytes_into(&huge)),
        WeightsError::BadHeaderLength { .. }
    ));
    let no_cfg = edit_header(&good, |h| {
        h.get_mut("__metadata__")
            .unwrap()
            .as_object_mut()
            .unwrap()
            .remove(weights::META_CONFIG);
    });
    assert!(matches!(
        err(a.load_bytes_into(&no_cfg)),
        WeightsError::BadMetadata {
            key: weights::META_CONFIG,
            ..
        }
    ));
    // Overlapping ranges: point one tensor at another's bytes.
    let overlap = edit_header(&good, |h| {
        let first = h
            .iter()
            .find(|(k, _)| *k != "__metadata__")
            .map(|(_, v)| v["data_offsets"].clone())
            .unwrap();
        let second = a.store().vars().keys().nth(1).unwrap().clone();
        let len = h[&second]["data_offsets"][1].as_u64().unwrap()
            - h[&second]["data_offsets"][0].as_u64().unwrap();
        let s = first[0].as_u64().unwrap();
        h.get_mut(&second).unwrap()["data_offsets"] = serde_json::json!([s, s + len]);
    });
    assert!(matches!(
        err(a.load_bytes_into(&overlap)),
        WeightsError::BadDataRange { .. }
    ));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Any single corrupted byte or truncation is an error or a clean load, never a panic.
    #[test]
    fn mod_006_corrupted_files_never_panic(pos in 0usize..4096, byte in any::<u8>(), cut in 0usize..4096) {
        let a = Agent::new(&AgentConfig::vanilla_ppo(Preset::Small), 3).unwrap();
        let mut bytes = a.to_bytes().unwrap();
        let p = pos % bytes.len();
        bytes[p] = byte;
        let _ = weights::parse(&bytes);
        let _ = Agent::from_bytes(&bytes);
        let c = cut % bytes.len();
        prop_assert!(Agent::from_bytes(&bytes[..c]).is_err());
    }
}

/// MOD-021: a weights file whose config asks for more values than a network may hold
/// (`d_ff` = 2⁴⁰, the VAE's hidden width 2⁴⁰, or sizes whose product overflows) is refused
/// with a typed config error before anything is allocated, instead of aborting the process.
#[test]
fn mod_021_oversized_configs_in_files_are_typed_errors_not_aborts() {
    let a = small();
    let bytes = a.to_bytes().unwrap();
    let cfg = a.config().to_json();
    let d_ff = cfg
        .split("\"d_ff\":")
        .nth(1)
        .and_then(|r| r.split(|c: char| !c.is_ascii_digit()).next())
        .expect("the config names d_ff")
        .to_string();
    for (from, to) in [
        (
            format!("\"d_ff\":{d_ff}"),
            "\"d_ff\":1099511627776".to_string(),
        ),
        (format!("\"d_ff\":{d_ff}"), format!("\"d_ff\":{}", u64::MAX)),
    ] {
        let bad = edit_header(&bytes, |h| {
            let meta = h.get_mut("__metadata__").unwrap();
            let c = meta[weights::META_CONFIG]
                .as_str()
                .unwrap()
                .replace(&from, &to);
            meta[weights::META_CONFIG] = c.into();
        });
        match Agent::from_bytes(&bad) {
            Err(ModelError::Config(m)) => assert!(m.contains("values"), "{m}"),
            other => panic!("{to}: expected a config error, got {:?}", other.map(|_| ())),
        }
    }
    // Within MAX_PARAMS but beyond the file's own values (d_ff × 64, ~10⁷ values more): refused
    // as the network grows past what the file holds, not after building it to compare shapes.
    let wide: usize = d_ff.parse::<usize>().expect("d_ff is a number") * 64;
    let bad = edit_header(&bytes, |h| {
        let meta = h.get_mut("__metadata__").unwrap();
        let c = meta[weights::META_CONFIG]
            .as_str()
            .unwrap()
            .replace(&format!("\"d_ff\":{d_ff}"), &format!("\"d_ff\":{wide}"));
        meta[weights::META_CONFIG] = c.into();
    });
    match Agent::from_bytes(&bad) {
        Err(ModelError::Config(m)) => assert!(
            m.contains(&format!(
                "past {} values",
                weights::parse(&bytes).unwrap().value_count()
            )),
            "{m}"
        ),
        other => panic!(
            "d_ff {wide}: expected a config error, got {:?}",
            other.map(|_| ())
        ),
    }
    // Built directly, too: the limit is in the parameter store every network is built through.
    let mut huge = AgentConfig::ta_ppo(Preset::Small);
    if let Some(v) = huge.vae.as_mut() {
        v.hidden = 1 << 40;
    }
    assert!(matches!(Agent::new(&huge, 1), Err(ModelError::Config(_))));
}
