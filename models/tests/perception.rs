//! The Transformer Perception Module: tokens, shapes, attention maps, channel latents,
//! determinism.

mod common;

use aeronav_models::config::PerceptionConfig;
use aeronav_models::params::ParamStore;
use aeronav_models::vit::{token_ranges, PerceptionModule};
use aeronav_models::ModelError;
use candle_core::Tensor;
use common::{input, max_abs_diff, vec_f32};
use fsw::icd::Channel;

fn build(cfg: &PerceptionConfig, seed: u64) -> (ParamStore, PerceptionModule) {
    let mut store = ParamStore::new(seed);
    let m = PerceptionModule::new(&mut store, cfg).unwrap();
    (store, m)
}

#[test]
fn mod_001_paper_preset_is_spec_section_3() {
    let c = PerceptionConfig::paper();
    assert_eq!(c.lidar_tokens(), 64);
    assert_eq!(c.camera_tokens(), 120);
    assert_eq!(c.num_tokens(), 186);
    assert_eq!((c.n_layers, c.n_heads, c.d_model, c.d_k()), (6, 8, 256, 32));
    assert_eq!(c.lidar_grid, fsw::icd::LIDAR_GRID_DIMS);
    assert_eq!(c.camera_res, fsw::icd::CAMERA_TOKEN_RES_PAPER);
    let (store, _) = build(&c, 1);
    // Independent count of the architecture described in docs/models.md.
    let d = 256;
    let lin = |i: usize, o: usize| i * o + o;
    let tokenizers = lin(128, d) + lin(1024, d) + lin(27, d) + lin(d, d) + lin(2, d) + lin(d, d);
    let layer = 2 * d + lin(d, 3 * d) + lin(d, d) + 2 * d + lin(d, 1024) + lin(1024, d);
    let expected = tokenizers + 186 * d + 6 * layer + 2 * d;
    assert_eq!(store.num_params(), expected);
    assert_eq!(store.num_params_under("vit.layer"), 6 * layer);
}

#[test]
fn mod_001_z_perct_shape_at_both_presets() {
    for (cfg, batch) in [
        (PerceptionConfig::small(), 3),
        (PerceptionConfig::paper(), 1),
    ] {
        let (_, m) = build(&cfg, 2);
        let x = input(cfg.lidar_grid, cfg.camera_res, batch, 9);
        let z = m.forward(&x).unwrap();
        assert_eq!(z.dims(), &[batch, cfg.d_model]);
        assert!(vec_f32(&z).iter().all(|v| v.is_finite()));
    }
}

#[test]
fn mod_002_attention_maps_are_row_stochastic_per_layer_and_head() {
    let cfg = PerceptionConfig::small();
    let (_, m) = build(&cfg, 3);
    let x = input(cfg.lidar_grid, cfg.camera_res, 2, 4);
    let (z, attn) = m.forward_with_attention(&x).unwrap();
    assert_eq!(attn.len(), cfg.n_layers);
    let t = cfg.num_tokens();
    for a in &attn {
        assert_eq!(a.dims(), &[2, cfg.n_heads, t, t]);
        let rows = vec_f32(&a.sum(3).unwrap());
        assert!(rows.iter().all(|s| (s - 1.0).abs() < 1e-5), "rows {rows:?}");
        assert!(vec_f32(a).iter().all(|&p| p >= 0.0));
    }
    assert_eq!(vec_f32(&z), vec_f32(&m.forward(&x).unwrap()));
    let share = aeronav_models::vit::modality_attention(&cfg, &attn[0]).unwrap();
    assert_eq!(share.len(), 2);
    for s in &share {
        assert!((s.iter().sum::<f32>() - 1.0).abs() < 1e-4, "{s:?}");
        assert!(s.iter().all(|&v| v > 0.0));
    }
    let wrong = attn[0].narrow(3, 0, 10).unwrap();
    assert!(aeronav_models::vit::modality_attention(&cfg, &wrong).is_err());
}

#[test]
fn mod_003_same_seed_same_bits_other_seed_differs() {
    let cfg = PerceptionConfig::small();
    let x = input(cfg.lidar_grid, cfg.camera_res, 2, 5);
    let z1 = vec_f32(&build(&cfg, 42).1.forward(&x).unwrap());
    let z2 = vec_f32(&build(&cfg, 42).1.forward(&x).unwrap());
    let z3 = vec_f32(&build(&cfg, 43).1.forward(&x).unwrap());
    let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&z1), bits(&z2));
    assert_ne!(bits(&z1), bits(&z3));
}

/// MOD-004: each modality's latent comes out of the pass that makes z_perct: it is bit for bit
/// the last layer's tokens of that modality pooled (the reference computation below), z_perct is
/// `forward`'s, and z_perct is the token-count-weighted mean of the four.
#[test]
fn mod_004_channel_latents_come_from_the_one_pass() {
    let cfg = PerceptionConfig::small();
    let (_, m) = build(&cfg, 6);
    let a = input(cfg.lidar_grid, cfg.camera_res, 2, 7);
    let toks = m.tokens(&a).unwrap();
    let (z, per) = m.pooled_from_tokens(&toks).unwrap();
    assert_eq!(vec_f32(&z), vec_f32(&m.forward(&a).unwrap()));
    let h = m.hidden(&Tensor::cat(&toks, 1).unwrap()).unwrap();
    let r = token_ranges(&cfg);
    assert_eq!(
        (r[0].len(), r[1].len(), r[2].len(), r[3].len()),
        (16, 30, 1, 1)
    );
    let mut weighted = z.zeros_like().unwrap();
    for c in Channel::ALL {
        let range = r[c.index()].clone();
        let reference = h
            .narrow(1, range.start, range.len())
            .unwrap()
            .mean(1)
            .unwrap();
        assert_eq!(
            vec_f32(&per[c.index()]),
            vec_f32(&reference),
            "{}",
            c.name()
        );
        let w = range.len() as f64 / cfg.num_tokens() as f64;
        weighted = (weighted + (&per[c.index()] * w).unwrap()).unwrap();
    }
    assert!(max_abs_diff(&weighted, &z) < 1e-5);

    // The camera reaches its own latent (and, through attention, the others).
    let mut b = a.clone();
    b.camera = (b.camera * 3.0).unwrap();
    let (_, per_b) = m.pooled_from_tokens(&m.tokens(&b).unwrap()).unwrap();
    assert!(max_abs_diff(&per[Channel::Rgbd.index()], &per_b[Channel::Rgbd.index()]) > 1e-4);
}

#[test]
fn mod_012_bad_config_and_bad_input_shapes_are_typed_errors() {
    let mut c = PerceptionConfig::small();
    c.lidar_patch = [5, 8, 8];
    assert!(matches!(c.validate(), Err(ModelError::Config(_))));
    let mut c = PerceptionConfig::small();
    c.n_heads = 5;
    assert!(matches!(
        PerceptionModule::new(&mut ParamStore::new(0), &c),
        Err(ModelError::Config(_))
    ));
    let cfg = PerceptionConfig::small();
    let (_, m) = build(&cfg, 0);
    let wrong = input(cfg.lidar_grid, [192, 160], 1, 0);
    match m.forward(&wrong) {
        Err(ModelError::Input { name, .. }) => assert_eq!(name, "camera"),
        other => panic!("expected a camera input error, got {other:?}"),
    }
}
