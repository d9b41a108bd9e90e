//! MOD-013: parity with an independent implementation. `python/parity/models_parity.py`
//! recomputes the tiny fixture agent in NumPy float64 from the weight file's bytes and config;
//! this test loads the same committed files and matches every output within 1e-4.
//! Regenerate with the commands in `examples/parity_fixture.rs`.

use std::path::Path;

use aeronav_models::detector::score_batch;
use aeronav_models::encoder::EncoderNet;
use aeronav_models::tokenizers::PerceptionInput;
use aeronav_models::Agent;
use candle_core::{Device, Tensor};

const TOL: f64 = 1e-4;

fn data(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn flat(v: &serde_json::Value) -> Vec<f64> {
    match v {
        serde_json::Value::Array(a) => a.iter().flat_map(flat).collect(),
        n => vec![n.as_f64().unwrap()],
    }
}

fn close(what: &str, ours: &[f32], theirs: &[f64]) {
    assert_eq!(ours.len(), theirs.len(), "{what}: length");
    for (i, (a, b)) in ours.iter().zip(theirs).enumerate() {
        let err = (*a as f64 - b).abs() / b.abs().max(1.0);
        assert!(err <= TOL, "{what}[{i}]: ours {a}, reference {b}");
    }
}

fn v(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

#[test]
fn mod_013_matches_independent_numpy_implementation() {
    let agent = Agent::load(&data("parity_weights.safetensors")).unwrap();
    let inp =
        candle_core::safetensors::load(data("parity_inputs.safetensors"), &Device::Cpu).unwrap();
    let reference: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data("parity_reference.json")).unwrap())
            .unwrap();
    let x = PerceptionInput {
        lidar: inp["lidar"].clone(),
        camera: inp["camera"].clone(),
        imu: inp["imu"].clone(),
        radiation: inp["radiation"].clone(),
    };
    let EncoderNet::Vit(vit) = agent.encoder.net() else {
        panic!("fixture is a ViT agent")
    };
    let (z, attn) = vit.forward_with_attention(&x).unwrap();
    close("z_perct", &v(&z), &flat(&reference["z_perct"]));
    close(
        "attention_layer0",
        &v(&attn[0]),
        &flat(&reference["attention_layer0"]),
    );
    close(
        "actor_mean",
        &v(&agent.actor.mean(&z).unwrap()),
        &flat(&reference["actor_mean"]),
    );
    close(
        "actor_log_prob",
        &v(&agent.actor.log_prob(&z, &inp["action"]).unwrap()),
        &flat(&reference["actor_log_prob"]),
    );
    let zs = Tensor::stack(&[z.clone(), (&z * 0.5).unwrap(), z.clone()], 0).unwrap();
    let starts = Tensor::zeros((3, 2), candle_core::DType::F32, &Device::Cpu).unwrap();
    let init = agent.critic.initial_state(2).unwrap();
    let (values, _) = agent.critic.forward_sequence(&zs, &starts, &init).unwrap();
    close(
        "critic_values",
        &v(&values),
        &flat(&reference["critic_values"]),
    );
    let scores = score_batch(&agent, &x).unwrap().unwrap();
    let overall: Vec<f32> = scores.iter().map(|s| s.overall).collect();
    close(
        "score_overall",
        &overall,
        &flat(&reference["score_overall"]),
    );
    let channel: Vec<f32> = scores.iter().flat_map(|s| s.channel).collect();
    close(
        "score_channel",
        &channel,
        &flat(&reference["score_channel"]),
    );
}
