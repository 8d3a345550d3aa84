//! `Prepared`: frames come from curb-data's on-disk cache, training batches get the epoch's
//! augmentation, validation batches never do, and Leddar inputs only when the config asks.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::path::Path;

use curb_model::TrainConfig;
use curb_model::data::{Batch, Prepared};
use curb_model::model::Branches;

fn dataset(dir: &Path) {
    curb_sim::simulate(&curb_sim::SimConfig::default(), dir, 24, 5, &mut |_| {}).unwrap();
}

fn fill(p: &Prepared, idx: &[usize], epoch: Option<usize>) -> Batch {
    let mut b = Batch::default();
    p.batches(epoch).unwrap().fill(idx, &mut b).unwrap();
    b
}

#[test]
fn train_batches_are_augmented_per_epoch_and_val_batches_are_not() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let cache = tmp.path().join("cache");
    dataset(&data);
    let cfg = TrainConfig::default();
    assert!(cfg.augment.enabled, "augmentation is on by default");
    let p = Prepared::open(&data, &cfg, &cache, &|_, _| {}).unwrap();
    let caches: Vec<_> = std::fs::read_dir(&cache).unwrap().collect();
    assert_eq!(caches.len(), 1, "one cache file for the dataset");

    let idx: Vec<usize> = p.train.iter().copied().take(6).collect();
    let val = fill(&p, &idx, None);
    assert_eq!(val.n, idx.len());
    assert_eq!(val.images.len(), idx.len() * 225 * 225);
    assert_eq!(val, fill(&p, &idx, None), "validation batches are fixed");
    // The validation image is the cached frame, normalized as the config says (by default by
    // its own mean and standard deviation).
    let g = p.gray(idx[0]).unwrap();
    let image = cfg.preprocess.resolve().image;
    assert!(image.per_frame);
    let expected = image.normalize(&curb_data::GrayFrame(g));
    assert!(
        (val.images[1000] - expected[1000]).abs() < 1e-6,
        "val image = normalized cached frame"
    );

    let e0 = fill(&p, &idx, Some(0));
    assert_eq!(
        e0,
        fill(&p, &idx, Some(0)),
        "an epoch's draw is reproducible"
    );
    assert_ne!(e0.images, val.images, "train images are augmented");
    assert_ne!(
        e0.images,
        fill(&p, &idx, Some(1)).images,
        "each epoch draws anew"
    );
    assert_eq!(
        e0.leddar, val.leddar,
        "Leddar inputs are not augmented by default"
    );
    assert_eq!(e0.labels, val.labels);

    let mut off = cfg.clone();
    off.augment.enabled = false;
    let q = Prepared::open(&data, &off, &cache, &|_, _| {}).unwrap();
    assert_eq!(fill(&q, &idx, Some(0)), val, "augment.enabled = false");

    // With Leddar augmentation the training batches' Leddar inputs change, and the camera's
    // draw, the labels and the validation batches stay as they were.
    let mut noisy = cfg.clone();
    noisy.augment.leddar_noise_m = 0.05;
    noisy.augment.leddar_dropout = 0.1;
    let r = Prepared::open(&data, &noisy, &cache, &|_, _| {}).unwrap();
    let n0 = fill(&r, &idx, Some(0));
    assert_ne!(n0.leddar, e0.leddar, "train Leddar inputs are augmented");
    assert_eq!(n0.images, e0.images, "the camera's draw is the same");
    assert_eq!(n0.labels, e0.labels);
    assert_eq!(fill(&r, &idx, None), val, "validation batches are fixed");
}

#[test]
fn single_branch_batches_leave_the_other_input_empty() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let cache = tmp.path().join("cache");
    dataset(&data);
    let mut cfg = TrainConfig::default();
    cfg.model.branches = Branches::Leddar;
    let p = Prepared::open(&data, &cfg, &cache, &|_, _| {}).unwrap();
    assert!(!cache.exists(), "no frame cache without a camera branch");
    let b = fill(&p, &p.train[..4], Some(0));
    assert!(b.images.is_empty());
    assert_eq!(b.leddar.len(), 4 * 16);

    cfg.model.branches = Branches::Camera;
    let p = Prepared::open(&data, &cfg, &cache, &|_, _| {}).unwrap();
    let b = fill(&p, &p.train[..4], None);
    assert!(b.leddar.is_empty());
    assert_eq!(b.images.len(), 4 * 225 * 225);
}

#[test]
fn mixed_in_frames_join_train_only_and_batches_read_them_from_their_own_dataset() {
    let tmp = tempfile::tempdir().unwrap();
    let (data, sim, cache) = (
        tmp.path().join("data"),
        tmp.path().join("sim"),
        tmp.path().join("cache"),
    );
    dataset(&data);
    curb_sim::simulate(&curb_sim::SimConfig::default(), &sim, 30, 9, &mut |_| {}).unwrap();
    let mut cfg = TrainConfig::default();
    cfg.augment.enabled = false;
    let alone = Prepared::open(&data, &cfg, &cache, &|_, _| {}).unwrap();
    let mut p = Prepared::open(&data, &cfg, &cache, &|_, _| {}).unwrap();
    assert_eq!(p.mix_in(&sim, &cfg, &cache, &|_, _| {}).unwrap(), 30);
    assert_eq!(p.own_samples(), alone.samples.len());
    assert_eq!(p.samples.len(), alone.samples.len() + 30);
    assert_eq!(p.val, alone.val, "val stays the dataset's own");
    assert_eq!(p.run_split, alone.run_split, "the split record too");
    assert_eq!(
        p.train.len(),
        alone.train.len() + 30,
        "every mixed frame trains"
    );
    assert!(p.train.starts_with(&alone.train));
    assert_eq!(p.mixed_root(), Some(sim.as_path()));

    // A batch of own and mixed samples: the own ones first, as the dataset alone gives them,
    // then the mixed ones as the simulated dataset alone gives them.
    let own: Vec<usize> = alone.train.iter().copied().take(3).collect();
    let first = p.own_samples();
    let idx = [first + 4, own[0], first, own[1], own[2]];
    let b = fill(&p, &idx, Some(0));
    let o = fill(&alone, &own, Some(0));
    let mut sim_cfg = cfg.clone();
    sim_cfg.data.val_fraction = 0.01;
    let s = Prepared::open(&sim, &sim_cfg, &cache, &|_, _| {}).unwrap();
    let at = |k: usize| {
        s.samples
            .iter()
            .position(|x| x.camera == p.samples[k].camera)
            .unwrap()
    };
    let m = fill(&s, &[at(first + 4), at(first)], None);
    assert_eq!(b.n, 5);
    assert_eq!(b.images[..3 * 225 * 225], o.images[..]);
    assert_eq!(b.images[3 * 225 * 225..], m.images[..]);
    assert_eq!(b.leddar[..3 * 16], o.leddar[..]);
    assert_eq!(b.leddar[3 * 16..], m.leddar[..]);
    assert_eq!(b.labels[..3], o.labels[..]);
    assert_eq!(b.labels[3..], m.labels[..]);
    assert_eq!(p.gray(first).unwrap(), s.gray(at(first)).unwrap());
    assert!(
        p.mix_in(&sim, &cfg, &cache, &|_, _| {}).is_err(),
        "one dataset mixes in"
    );
    // A draw no smaller than the pool (the default 12 000 against 30 here) is the whole pool.
    assert_eq!(p.epoch_train(0, 3), p.train);
    assert_eq!(p.epoch_train_len(), p.train.len());
    assert_eq!(p.mixed_per_epoch(), Some(30));

    // 12 of the 30 each epoch: the own train frames whole, then a fresh draw of mixed ones.
    cfg.data.sim_mix_per_epoch = 12;
    let mut q = Prepared::open(&data, &cfg, &cache, &|_, _| {}).unwrap();
    q.mix_in(&sim, &cfg, &cache, &|_, _| {}).unwrap();
    assert_eq!(q.train, p.train, "the pool is the same");
    assert_eq!(q.mixed_per_epoch(), Some(12));
    let own_train = alone.train.len();
    assert_eq!(q.epoch_train_len(), own_train + 12);
    let mut seen = std::collections::BTreeSet::new();
    let mut draws = Vec::new();
    for epoch in 0..6 {
        let e = q.epoch_train(5, epoch);
        assert_eq!(e.len(), q.epoch_train_len());
        assert_eq!(
            e[..own_train],
            alone.train[..],
            "epoch {epoch}: the own frames"
        );
        let mixed = &e[own_train..];
        assert!(mixed.windows(2).all(|w| w[0] < w[1]), "distinct, in order");
        assert!(mixed.iter().all(|&i| i >= first && i < q.samples.len()));
        assert_eq!(q.epoch_train(5, epoch), e, "a function of (seed, epoch)");
        seen.extend(mixed.iter().copied());
        draws.push(mixed.to_vec());
    }
    assert!(
        draws.windows(2).any(|w| w[0] != w[1]),
        "each epoch draws anew"
    );
    assert_ne!(
        q.epoch_train(6, 0),
        q.epoch_train(5, 0),
        "another seed draws others"
    );
    assert!(
        seen.len() > 12,
        "the epochs reach beyond one draw: {}",
        seen.len()
    );
}
