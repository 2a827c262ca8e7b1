//! `odip bench`: the speed figures of the cell, on the workloads of the peer
//! scripts in `shared/peers` (MuJoCo, PyBullet), so that ratios can be taken
//! from one run. See `bench/compare.sh` for the side-by-side run.

use std::time::Instant;

use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use odip_agent::{GraspPolicy, RetryRule, TopDownPolicy};
use odip_env::cell::{top_down_rotation, Randomization, Scene};
use odip_env::dataset::{generate, DatasetKind};
use odip_env::render::{Camera, Intrinsics};
use odip_env::{Category, Cell, CellConfig, ResetOptions, Table};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Repetitions of each workload (more = steadier medians).
    #[arg(long, default_value_t = 3)]
    pub reps: usize,
    /// Skip the dataset-generation figure (it writes to a temp folder).
    #[arg(long)]
    pub skip_dataset: bool,
}

#[derive(Serialize, Default)]
struct Figures {
    adapter: String,
    physics_dt: f32,
    settle_wall_s_median: f64,
    settle_sim_s_median: f64,
    settle_us_per_step: f64,
    rest_us_per_step: f64,
    render_640x480_ms_median: f64,
    render_128x128_ms_median: f64,
    render_256x256_ms_median: f64,
    pick_reset_s_median: f64,
    pick_step_s_median: f64,
    pick_env_steps_per_s: f64,
    pick_success: f64,
    gor_steps_per_s: f64,
    gor_step_s_median: f64,
    gor_label_rate: f64,
    dense_ycb2d_images_per_s_1_thread: f64,
    dense_ycb2d_images_per_s_all_threads: f64,
    threads: usize,
    cell_rss_mb: f64,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        0.0
    } else {
        v[v.len() / 2]
    }
}

/// The peers' pile: 20 objects ~5 cm (here the cell's own four novel categories, 5 each).
fn pile() -> Vec<Category> {
    (0..20).map(|i| Category::NOVEL[i % 4]).collect()
}

/// The peers' render camera: 0.7 m from (0, 0, 0.03), pitch −55°, vertical FOV 60°.
fn peer_camera(w: u32, h: u32) -> Camera {
    let pitch = 55f32.to_radians();
    let target = Point3::new(0.0, 0.0, 0.03);
    let eye = target + Vector3::new(0.7 * pitch.cos(), 0.0, 0.7 * pitch.sin());
    Camera::look_at(Intrinsics::from_vfov(w, h, 60.0, 0.01, 3.0), eye, target, Vector3::z())
}

fn time_ms(n: usize, mut f: impl FnMut()) -> f64 {
    let mut v: Vec<f64> = (0..n)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    median(&mut v)
}

fn rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmRSS:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok()))
        .map(|kb| kb / 1024.0)
        .unwrap_or(0.0)
}

pub fn run(a: BenchArgs) -> anyhow::Result<()> {
    let mut f = Figures::default();
    let cfg = CellConfig::default();
    let norand = Randomization::none();
    let mut rng = ChaCha8Rng::seed_from_u64(123);

    // one cell's resident memory, measured before anything else is allocated
    {
        let mut cell = Cell::new(cfg.clone())?;
        let (mut obs, _) = cell.reset(0, &ResetOptions::default())?;
        let mut policy = TopDownPolicy::default();
        for _ in 0..3 {
            let c = policy.propose(&obs, cell.envelope())?;
            let Some(c) = c.first() else { break };
            obs = cell.step(&c.action)?.observation;
        }
        f.cell_rss_mb = rss_mb();
    }

    let mut scene = Scene::new(cfg.physics.clone(), cfg.gripper.clone(), 128, cfg.focal_256)?;
    f.adapter = scene.adapter_name();
    f.physics_dt = cfg.physics.dt;

    // physics: drop and settle the 20-object pile, then rest
    let (mut walls, mut sims, mut us, mut rest) = (vec![], vec![], vec![], vec![]);
    for rep in 0..a.reps.max(1) * 2 {
        scene.clear(128, cfg.focal_256, &norand, &mut rng);
        let steps0 = scene.world.steps;
        let t = Instant::now();
        let (sim, _) = scene.drop_pile(&pile(), Table::N, 0.19, 0.06, &mut ChaCha8Rng::seed_from_u64(rep as u64));
        let wall = t.elapsed().as_secs_f64();
        let n = (scene.world.steps - steps0) as f64;
        walls.push(wall);
        sims.push(sim as f64);
        us.push(wall / n * 1e6);
        let t = Instant::now();
        let n_rest = (1.0 / cfg.physics.dt) as usize;
        for _ in 0..n_rest {
            scene.world.step();
        }
        rest.push(t.elapsed().as_secs_f64() / n_rest as f64 * 1e6);
    }
    f.settle_wall_s_median = median(&mut walls);
    f.settle_sim_s_median = median(&mut sims);
    f.settle_us_per_step = median(&mut us);
    f.rest_us_per_step = median(&mut rest);

    // rendering: RGB + depth + instance ids, one pass, read back
    for (w, h, slot) in [(640u32, 480u32, 0), (128, 128, 1), (256, 256, 2)] {
        let cam = peer_camera(w, h);
        scene.render_table_from(Table::N, &cam)?;
        let ms = time_ms(30 * a.reps.max(1), || {
            let _ = scene.render_table_from(Table::N, &cam);
        });
        match slot {
            0 => f.render_640x480_ms_median = ms,
            1 => f.render_128x128_ms_median = ms,
            _ => f.render_256x256_ms_median = ms,
        }
    }

    // the peers' pick env: reset = pile + settle + one 128² RGB-D; step = descend 0.2 s, close 0.25 s, lift 0.5 s, one 128² RGB-D
    let cam = peer_camera(128, 128);
    let (mut resets, mut steps, mut succ) = (vec![], vec![], 0usize);
    let dt = cfg.physics.dt;
    for ep in 0..a.reps.max(1) * 2 {
        let t = Instant::now();
        scene.clear(128, cfg.focal_256, &norand, &mut rng);
        scene.drop_pile(&pile(), Table::N, 0.19, 0.06, &mut ChaCha8Rng::seed_from_u64(1000 + ep as u64));
        scene.render_table_from(Table::N, &cam)?;
        resets.push(t.elapsed().as_secs_f64());
        for _ in 0..5 {
            let (x, y, yaw) = (rng.random_range(-0.048..0.048f32), rng.random_range(-0.048..0.048f32), rng.random_range(-1.57..1.57f32));
            let t = Instant::now();
            let rot = top_down_rotation(yaw);
            let at = |z: f32| Isometry3::from_parts(Translation3::new(x, y, z), rot);
            let g = &scene.gripper;
            g.teleport(&mut scene.world, at(0.25), cfg.gripper.max_opening);
            for (dur, z0, z1, close) in [(0.2f32, 0.25f32, 0.02f32, false), (0.25, 0.02, 0.02, true), (0.5, 0.02, 0.25, false)] {
                if close {
                    g.command_opening(&mut scene.world, 0.0);
                }
                let n = (dur / dt).round() as usize;
                for k in 1..=n {
                    g.drive_to(&mut scene.world, at(z0 + (z1 - z0) * k as f32 / n as f32));
                    scene.world.step();
                }
            }
            succ += scene.on_table(Table::N).iter().any(|&i| scene.world.pose(scene.objects[i].body).is_some_and(|p| p.translation.z > 0.12)) as usize;
            scene.render_table_from(Table::N, &cam)?;
            scene.park_gripper();
            steps.push(t.elapsed().as_secs_f64());
        }
    }
    f.pick_success = succ as f64 / steps.len() as f64;
    f.pick_reset_s_median = median(&mut resets);
    f.pick_step_s_median = median(&mut steps);
    f.pick_env_steps_per_s = 5.0 / (f.pick_reset_s_median + 5.0 * f.pick_step_s_median);
    drop(scene);

    // the full GOR step at the default size (256², 5 support views)
    let mut cell = Cell::new(cfg.clone())?;
    let mut policy = TopDownPolicy::default();
    let (mut gor, mut labels) = (vec![], 0usize);
    let t_all = Instant::now();
    for ep in 0..a.reps.max(1) {
        let (mut obs, _) = cell.reset(ep as u64, &ResetOptions::default())?;
        let mut retry = RetryRule::default();
        for _ in 0..8 {
            let c = policy.propose(&obs, cell.envelope())?;
            let Some(c) = retry.choose(&c) else { break };
            let t = Instant::now();
            let out = cell.step(&c.action)?;
            gor.push(t.elapsed().as_secs_f64());
            labels += out.record.is_some() as usize;
            retry.record(c, out.info.grasp_success);
            obs = out.observation;
            if out.terminated {
                break;
            }
        }
    }
    let _ = t_all;
    f.gor_label_rate = labels as f64 / gor.len().max(1) as f64;
    f.gor_steps_per_s = gor.len() as f64 / gor.iter().sum::<f64>();
    f.gor_step_s_median = median(&mut gor);
    drop(cell);

    // dense-ycb2d generation
    f.threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    if !a.skip_dataset {
        let dir = std::env::temp_dir().join(format!("odip-bench-{}", std::process::id()));
        for (threads, slot) in [(1usize, 0), (f.threads, 1)] {
            let n = 12 * threads;
            let t = Instant::now();
            generate(DatasetKind::DenseYcb2d, n, 7, 256, threads, &dir, &|_| {})?;
            let ips = n as f64 / t.elapsed().as_secs_f64();
            if slot == 0 {
                f.dense_ycb2d_images_per_s_1_thread = ips
            } else {
                f.dense_ycb2d_images_per_s_all_threads = ips
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    if a.json {
        println!("{}", serde_json::to_string_pretty(&f)?);
    } else {
        println!("adapter: {}", f.adapter);
        println!(
            "physics  pile of 20 drop+settle: wall {:.3} s, sim {:.2} s, {:.1} us/step (dt {:.4} s); resting {:.1} us/step",
            f.settle_wall_s_median, f.settle_sim_s_median, f.settle_us_per_step, f.physics_dt, f.rest_us_per_step
        );
        println!(
            "render   RGB+depth+ids one pass + readback: 640x480 {:.2} ms, 256x256 {:.2} ms, 128x128 {:.2} ms",
            f.render_640x480_ms_median, f.render_256x256_ms_median, f.render_128x128_ms_median
        );
        println!(
            "pick env reset {:.3} s, step {:.4} s -> {:.1} env-steps/s incl. resets (random picks succeed {:.0}%)",
            f.pick_reset_s_median,
            f.pick_step_s_median,
            f.pick_env_steps_per_s,
            f.pick_success * 100.0
        );
        println!(
            "GOR      {:.1} steps/s (median {:.3} s; {:.0}% produced a label) at 256x256, 5 views",
            f.gor_steps_per_s,
            f.gor_step_s_median,
            f.gor_label_rate * 100.0
        );
        println!(
            "dataset  dense-ycb2d {:.1} images/s on 1 thread, {:.1} on {} threads",
            f.dense_ycb2d_images_per_s_1_thread, f.dense_ycb2d_images_per_s_all_threads, f.threads
        );
        println!("memory   one cell after an episode: {:.0} MB resident", f.cell_rss_mb);
    }
    Ok(())
}
