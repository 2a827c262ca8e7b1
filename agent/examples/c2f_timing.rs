//! Where the learned grasp policy's proposal time goes (a benchmark, not a test): the
//! cloud's neighbour index, the network's forward pass, and decoding (collision checks
//! and grasp NMS), on dense N-table piles of the four novel categories, on rayon's
//! threads (`RAYON_NUM_THREADS=1` for one). Also prints a digest of the proposed
//! grasps: a faster build must propose the same, and so must any thread count.
//!
//! `RAYON_NUM_THREADS=1 cargo run --release --example c2f_timing [PILES] [default-malloc] [c2f] [--pairs SEEDS PAIRS] [--model PATH]`
//! (`default-malloc`: skip [`odip_agent::keep_freed_memory`], as the CLI does not;
//! `c2f`: the network's decoded grasps alone, as the built-in policy `c2f`;
//! `--pairs`: the antipodal sampler's seeds and pairs of the `learned` policy;
//! `--model`: a checkpoint instead of the shipped one).
use nalgebra::Point3;
use odip_agent::grasp::{C2fModel, C2fPolicy, CloudIndex, GraspPolicy, INDEX_K};
use odip_env::{Category, Cell, CellConfig, ResetOptions};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let piles: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(8);
    if !args.iter().any(|a| a == "default-malloc") {
        odip_agent::keep_freed_memory();
    }
    let cfg = CellConfig::default();
    let mut cell = Cell::new(cfg.clone())?;
    let model = match args.iter().position(|a| a == "--model") {
        Some(i) => C2fModel::load(args.get(i + 1).ok_or("--model needs a path")?)?,
        None => C2fModel::shipped()?,
    };
    let mut policy = C2fPolicy::new(model, cfg.gripper.clone());
    if args.iter().any(|a| a == "c2f") {
        policy.analytic = None;
    }
    if let (Some(i), Some(a)) = (args.iter().position(|a| a == "--pairs"), policy.analytic.as_mut()) {
        let mut nums = args[i + 1..].iter().map_while(|s| s.parse::<usize>().ok());
        a.seeds = nums.next().unwrap_or(a.seeds);
        a.pairs = nums.next().unwrap_or(a.pairs);
    }
    match &policy.analytic {
        Some(a) => println!("policy learned: decoded grasps and antipodal pairs ({} seeds, {} pairs)", a.seeds, a.pairs),
        None => println!("policy c2f: decoded grasps alone"),
    }
    const REPEAT: usize = 5;
    let (mut t_index, mut t_net, mut t_all) = (0.0, 0.0, 0.0);
    let mut digest = 0u64;
    for i in 0..piles {
        let category = Category::NOVEL[i % 4];
        let (obs, _) = cell.reset(i as u64, &ResetOptions { category: Some(category), pile_size: None })?;
        let cam = Point3::from(obs.n_camera.world_from_camera.translation.vector);
        for _ in 0..REPEAT {
            let t = Instant::now();
            let index = std::hint::black_box(CloudIndex::new(&obs.cloud, INDEX_K, cam));
            t_index += t.elapsed().as_secs_f64();
            let t = Instant::now();
            let rows = policy.rows(&index);
            std::hint::black_box(policy.model.scores(&index, &rows)?);
            t_net += t.elapsed().as_secs_f64();
            let t = Instant::now();
            let c = policy.propose(&obs, cell.envelope())?;
            t_all += t.elapsed().as_secs_f64();
            assert!(!c.is_empty(), "no grasp proposed on pile {i}");
            for g in &c {
                for v in g.action.position.iter().chain(&g.action.orientation).chain([&g.action.width, &g.score]) {
                    digest = digest.rotate_left(5) ^ v.to_bits() as u64;
                }
            }
        }
    }
    let ms = |s: f64| 1000.0 * s / (piles * REPEAT) as f64;
    println!(
        "per proposal ({piles} piles x {REPEAT}): {:.1} ms (neighbour index {:.1} ms, network up to the scores {:.1} ms, fine outputs of the decoded points, decoding and collision checks {:.1} ms)",
        ms(t_all),
        ms(t_index),
        ms(t_net),
        ms(t_all - t_index - t_net)
    );
    println!("digest of the proposals: {digest:016x}");
    Ok(())
}
