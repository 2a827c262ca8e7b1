//! Detector behaviour on a synthetic squares dataset: reading the `odip dataset` layout,
//! seeded determinism, checkpoint round trips, and overfitting a handful of images.
mod common;

use odip_agent::detect::{
    evaluate, evaluate_on, train_conventional_on, train_fsod_on, BoxPredictor, ConventionalModel, FewShotModel, ImageSet, SupportSet, TrainConfig,
};

#[test]
fn dataset_round_trips_through_disk() {
    let set = common::squares(4, 64, 3, 1, true);
    let dir = common::tmp_dir("roundtrip");
    common::write(&set, &dir);
    let back = ImageSet::load(&dir).unwrap();
    assert_eq!(back.coco, set.coco);
    assert_eq!(back.images, set.images);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn same_seed_gives_bit_identical_losses() {
    let set = common::squares(6, 64, 3, 2, true);
    let cfg = TrainConfig { steps: 4, ..TrainConfig::smoke() };
    let a = train_fsod_on(&cfg, &set).unwrap().1.losses;
    let b = train_fsod_on(&cfg, &set).unwrap().1.losses;
    assert_eq!(a, b);
    let c = train_fsod_on(&TrainConfig { seed: 1, ..cfg.clone() }, &set).unwrap().1.losses;
    assert_ne!(a, c);
    let a = train_conventional_on(&cfg, &set).unwrap().1.losses;
    let b = train_conventional_on(&cfg, &set).unwrap().1.losses;
    assert_eq!(a, b);
    assert!(a.iter().all(|l| l.is_finite()));
}

#[test]
fn checkpoints_round_trip_exactly() {
    let set = common::squares(6, 64, 3, 3, false);
    let cfg = TrainConfig { steps: 3, ..TrainConfig::smoke() };
    let (model, _) = train_fsod_on(&cfg, &set).unwrap();
    let dir = common::tmp_dir("ckpt");
    model.save(dir.join("fsod")).unwrap();
    let back = FewShotModel::load(dir.join("fsod")).unwrap();
    let supports = SupportSet::sample(&set, 3, 32, 6.0, 0);
    for img in &set.images {
        assert_eq!(model.predict(img, Some(&supports)).unwrap(), back.predict(img, Some(&supports)).unwrap());
    }
    // Names documented in `detect::model`.
    let tensors = candle_core::safetensors::load(dir.join("fsod.safetensors"), &candle_core::Device::Cpu).unwrap();
    assert_eq!(tensors["trunk.stem1.conv.weight"].dims(), &[8, 3, 3, 3]);
    assert_eq!(tensors["cisa.q.weight"].dims(), &[32, 16]);
    assert_eq!(tensors["head.out.weight"].dims(), &[5, 32, 1, 1]);
    assert!(FewShotModel::load(dir.join("missing")).is_err());

    let (conv, _) = train_conventional_on(&cfg, &set).unwrap();
    conv.save(dir.join("conv")).unwrap();
    let back = ConventionalModel::load(dir.join("conv")).unwrap();
    assert_eq!(conv.predict(&set.images[0], None).unwrap(), back.predict(&set.images[0], None).unwrap());
    assert!(FewShotModel::load(dir.join("conv")).is_err(), "kind mismatch must be refused");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn prototype_logit_trains_saves_and_loads() {
    let set = common::squares(6, 64, 3, 3, false);
    let base = TrainConfig { steps: 3, ..TrainConfig::smoke() };
    let cfg = TrainConfig { model: odip_agent::detect::DetectorConfig { prototype_logit: true, ..base.model.clone() }, ..base.clone() };
    let (model, report) = train_fsod_on(&cfg, &set).unwrap();
    assert!(report.losses.iter().all(|l| l.is_finite()));
    let plain = train_fsod_on(&base, &set).unwrap().1.losses;
    assert_ne!(report.losses, plain, "the prototype logit changes the model");
    let dir = common::tmp_dir("proto");
    model.save(dir.join("fsod")).unwrap();
    let back = FewShotModel::load(dir.join("fsod")).unwrap();
    assert!(back.net.config().prototype_logit);
    let supports = SupportSet::sample(&set, 3, 32, 6.0, 0);
    assert_eq!(model.predict(&set.images[0], Some(&supports)).unwrap(), back.predict(&set.images[0], Some(&supports)).unwrap());
    let tensors = candle_core::safetensors::load(dir.join("fsod.safetensors"), &candle_core::Device::Cpu).unwrap();
    assert_eq!(tensors["proto.scale"].dims(), &[1]);
    assert_eq!(tensors["proto.offset"].dims(), &[1]);
    std::fs::remove_dir_all(dir).unwrap();
    // Off, the field is not written, so configs (checkpoints, runs' settings) read as
    // before it existed; those load with it off.
    let old = serde_json::to_value(&base.model).unwrap();
    assert!(old.get("prototype_logit").is_none(), "{old}");
    let cfg: odip_agent::detect::DetectorConfig = serde_json::from_value(old).unwrap();
    assert!(!cfg.prototype_logit);
    assert!(serde_json::to_value(&cfg).unwrap() == serde_json::to_value(&base.model).unwrap());
}

/// Several positive episodes a step: seeded like one, a different training, and a
/// training config stored before the field existed reads as one episode a step.
#[test]
fn several_positive_episodes_a_step_train_deterministically() {
    let set = common::squares(6, 64, 3, 2, false);
    assert!(
        (0..set.images.len()).any(|i| {
            let mut c: Vec<u32> = set.annotations(i).iter().map(|a| a.category_id).collect();
            c.sort();
            c.dedup();
            c.len() > 1
        }),
        "the set needs an image with two categories"
    );
    let one = TrainConfig { steps: 4, ..TrainConfig::smoke() };
    let many = TrainConfig { positive_episodes: 3, ..one.clone() };
    let a = train_fsod_on(&many, &set).unwrap().1.losses;
    assert_eq!(a, train_fsod_on(&many, &set).unwrap().1.losses);
    assert!(a.iter().all(|l| l.is_finite()));
    assert_ne!(a, train_fsod_on(&one, &set).unwrap().1.losses);
    let e = train_fsod_on(&TrainConfig { positive_episodes: 0, ..one.clone() }, &set).err().unwrap().to_string();
    assert!(e.contains("positive_episodes = 0"), "{e}");
    let e = train_fsod_on(&TrainConfig { mix_halves: f32::NAN, ..one.clone() }, &set).err().unwrap().to_string();
    assert!(e.contains("mix_halves = NaN"), "{e}");
    let mut old = serde_json::to_value(&one).unwrap();
    old.as_object_mut().unwrap().remove("positive_episodes");
    old.as_object_mut().unwrap().remove("mix_halves");
    let back: TrainConfig = serde_json::from_value(old).unwrap();
    assert_eq!(back, one);
}

/// Half-mixed queries: seeded like plain ones, and a different training.
#[test]
fn half_mixed_queries_train_deterministically() {
    let set = common::squares(6, 64, 3, 2, false);
    let plain = TrainConfig { steps: 4, positive_episodes: 3, ..TrainConfig::smoke() };
    let mixed = TrainConfig { mix_halves: 1.0, ..plain.clone() };
    let a = train_fsod_on(&mixed, &set).unwrap().1.losses;
    assert_eq!(a.len(), 4);
    assert!(a.iter().all(|l| l.is_finite()));
    assert_eq!(a, train_fsod_on(&mixed, &set).unwrap().1.losses);
    assert_ne!(a, train_fsod_on(&plain, &set).unwrap().1.losses);
}

/// A tiny few-shot detector memorises 8 images: AP50 near 1 on them, only boxes of the
/// supports' category. Numbers measured with seed 0; the bounds leave a margin.
#[test]
fn tiny_fsod_overfits_a_handful_of_images() {
    let set = common::squares(8, 64, 3, 4, false);
    let cfg = TrainConfig { steps: 400, lr: 3e-3, warmup: 20, jitter: 0.0, flip: false, ..TrainConfig::smoke() };
    let t0 = std::time::Instant::now();
    let (model, rep) = train_fsod_on(&cfg, &set).unwrap();
    let supports = SupportSet::sample(&set, 3, cfg.model.support_size, 6.0, 0);
    let ev = evaluate_on(&model, &set, Some(&supports)).unwrap();
    eprintln!("fsod: {:.1}s, loss {:?} -> {:?}\n{}", t0.elapsed().as_secs_f64(), rep.losses[0], rep.losses.last(), ev.summary.table());
    // Seed 0 measured AP 0.923, AP50 1.0.
    assert!(ev.summary.ap50 > 0.99, "AP50 {}", ev.summary.ap50);
    assert!(ev.summary.ap > 0.85, "AP {}", ev.summary.ap);
}

#[test]
fn tiny_conventional_detector_overfits_a_handful_of_images() {
    let set = common::squares(8, 64, 3, 5, false);
    let cfg = TrainConfig { steps: 300, lr: 3e-3, warmup: 20, jitter: 0.0, flip: false, ..TrainConfig::smoke() };
    let t0 = std::time::Instant::now();
    let (model, rep) = train_conventional_on(&cfg, &set).unwrap();
    let dir = common::tmp_dir("conv-eval");
    common::write(&set, &dir);
    let ev = evaluate(&model, &dir, None).unwrap();
    eprintln!("conv: {:.1}s, loss {:?} -> {:?}\n{}", t0.elapsed().as_secs_f64(), rep.losses[0], rep.losses.last(), ev.summary.table());
    // Seed 0 measured AP 1.0.
    assert!(ev.summary.ap50 > 0.99, "AP50 {}", ev.summary.ap50);
    assert!(ev.summary.ap > 0.9, "AP {}", ev.summary.ap);
    odip_agent::detect::draw_report(&ImageSet::load(&dir).unwrap(), &ev, 0.3, dir.join("drawn")).unwrap();
    assert!(dir.join("drawn/000000.png").exists());
    std::fs::remove_dir_all(dir).unwrap();
}

/// The `f_0` compiled into the library is the checkpoint in `models/detect/` (same
/// config, the same value in every tensor), so an installed binary needs no checkout.
#[test]
fn shipped_f0_is_the_checkpoint_in_models() {
    let shipped = FewShotModel::shipped_base().unwrap();
    let file = FewShotModel::load(concat!(env!("CARGO_MANIFEST_DIR"), "/models/detect/fsod_base")).unwrap();
    assert_eq!(shipped.net.config(), file.net.config());
    assert_eq!(shipped.net.config(), &odip_agent::detect::DetectorConfig::default());
    let (a, b) = (shipped.varmap.data().lock().unwrap(), file.varmap.data().lock().unwrap());
    assert_eq!(a.len(), b.len());
    for (name, va) in a.iter() {
        let values = |v: &candle_core::Var| v.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(values(va), values(&b[name]), "tensor {name}");
    }
}

/// Many-way episodes (two negatives, hard negatives, the competition loss, hue, grey and
/// support-scale augmentation) train deterministically; a run stopped after 3 of 6 steps
/// and resumed from its saved state (through the files, into a fresh model) ends with
/// the same losses and weights as one that never stopped; and a state of another
/// schedule is refused by name.
#[test]
fn many_way_training_resumes_bit_identically() {
    use odip_agent::detect::{fine_tune_fsod_resumable, Checkpoints, TrainState};
    let set = common::squares(6, 64, 3, 2, false);
    let cfg = TrainConfig {
        steps: 6,
        positive_episodes: 2,
        negatives: 2,
        hard_negatives: 0.5,
        compete: 1.0,
        hue: 0.3,
        grey: 0.3,
        support_scale: 0.2,
        ..TrainConfig::smoke()
    };
    let whole = FewShotModel::new(&cfg.model, cfg.seed).unwrap();
    let a = fine_tune_fsod_resumable(&whole, &cfg, &set, None, None, &mut Checkpoints::none(), &mut |_, _| true).unwrap();
    assert_eq!(a.losses.len(), 6);
    assert!(a.losses.iter().all(|l| l.is_finite()));
    assert!(a.last.compete.is_some_and(|c| c.is_finite() && c > 0.0), "{:?}", a.last);
    let plain = TrainConfig { steps: 6, positive_episodes: 2, ..TrainConfig::smoke() };
    assert_ne!(a.losses, train_fsod_on(&plain, &set).unwrap().1.losses);

    let dir = common::tmp_dir("resume");
    let path = dir.join("ckpt");
    let first = FewShotModel::new(&cfg.model, cfg.seed).unwrap();
    let mut saved = 0;
    let mut save = |s: &TrainState| {
        saved = s.step;
        s.save(&path, &first)
    };
    let mut ck = Checkpoints { every: 3, save: Some(&mut save) };
    let cut = fine_tune_fsod_resumable(&first, &cfg, &set, None, None, &mut ck, &mut |step, _| step < 2).unwrap();
    assert_eq!((cut.losses.len(), saved), (3, 3));

    let second = FewShotModel::new(&cfg.model, 99).unwrap();
    let state = TrainState::load(&path, &second).unwrap();
    assert_eq!(state.step, 3);
    let b = fine_tune_fsod_resumable(&second, &cfg, &set, None, Some(&state), &mut Checkpoints::none(), &mut |_, _| true).unwrap();
    assert_eq!(a.losses, b.losses);
    assert_eq!(whole.to_safetensors().unwrap(), second.to_safetensors().unwrap());

    let other = TrainConfig { steps: 8, ..cfg.clone() };
    let e = fine_tune_fsod_resumable(&second, &other, &set, None, Some(&state), &mut Checkpoints::none(), &mut |_, _| true).unwrap_err().to_string();
    assert!(e.contains("another schedule") && e.contains("\"steps\":6"), "{e}");
    let e = fine_tune_fsod_resumable(&second, &TrainConfig { hue: 0.7, ..cfg.clone() }, &set, None, None, &mut Checkpoints::none(), &mut |_, _| true)
        .unwrap_err()
        .to_string();
    assert!(e.contains("hue = 0.7"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}
