//! Grasp policies in the cell: the trait end to end with a policy of our own,
//! the antipodal sampler on one isolated object of each category, and clear
//! errors for clouds no policy can use.

use nalgebra::{Isometry3, Translation3, Vector3};
use odip_agent::grasp::{action_pose, box_corners, rotation_from_axes, C2fConfig, C2fModel, GripperShape};
use odip_agent::{AgentError, AntipodalPolicy, C2fPolicy, GraspCandidate, GraspPolicy, RandomPolicy, TopDownPolicy};
use odip_env::cell::ReachEnvelope;
use odip_env::{Category, Cell, CellConfig, GorAction, Observation, ResetOptions};

fn small_cell() -> Cell {
    Cell::new(CellConfig { image_size: 128, support_views: 1, support_size: 32, base_objects: (0, 0), ..Default::default() }).expect("cell")
}

/// Grasps the highest cloud point straight down: a policy written outside the crate.
struct Highest;

impl GraspPolicy for Highest {
    fn name(&self) -> &str {
        "highest"
    }
    fn propose(&mut self, obs: &Observation, envelope: &ReachEnvelope) -> odip_agent::Result<Vec<GraspCandidate>> {
        // 1 cm in from the tray walls, whose inner faces are in the cloud too
        let lim = envelope.xy_half - 0.01;
        let p = obs.cloud.iter().copied().filter(|p| p[0].abs() < lim && p[1].abs() < lim).max_by(|a, b| a[2].total_cmp(&b[2]));
        Ok(p.map(|p| GraspCandidate { action: GorAction::top_down(p[0], p[1], (p[2] - 0.015).max(0.014), 0.0, 0.085), score: p[2] }).into_iter().collect())
    }
}

#[test]
fn a_custom_policy_drives_the_cell() {
    let mut cell = small_cell();
    let (obs, _) = cell.reset(3, &ResetOptions { category: Some(Category::Cube), pile_size: Some(1) }).unwrap();
    let mut policy: Box<dyn GraspPolicy> = Box::new(Highest);
    let cands = policy.propose(&obs, cell.envelope()).unwrap();
    assert_eq!(cands.len(), 1);
    let out = cell.step(&cands[0].action).unwrap();
    assert_eq!(out.info.step, 1);
    // one cube lying flat, grasped across its top from straight above: held
    assert!(out.info.grasp_success, "finger gap {}", out.info.finger_gap);
}

#[test]
fn antipodal_grasps_an_isolated_object_of_each_category() {
    let mut cell = small_cell();
    let mut policy = AntipodalPolicy::default();
    for (i, cat) in Category::NOVEL.into_iter().enumerate() {
        let (mut obs, _) = cell.reset(10 + i as u64, &ResetOptions { category: Some(cat), pile_size: Some(1) }).unwrap();
        let mut ok = false;
        // the top three candidates, one after another (the object may move after a miss)
        for k in 0..3 {
            let cands = policy.propose(&obs, cell.envelope()).unwrap();
            assert!(!cands.is_empty(), "{cat:?}: no antipodal candidate");
            for c in &cands {
                c.action.validate(cell.envelope(), 0.085).expect("candidates lie within the reach envelope");
            }
            let out = cell.step(&cands[k.min(cands.len() - 1)].action).unwrap();
            if out.info.grasp_success {
                ok = true;
                break;
            }
            obs = out.observation;
        }
        assert!(ok, "{cat:?}: none of the top 3 antipodal grasps held the object");
    }
}

#[test]
fn invalid_clouds_are_rejected_with_clear_errors() {
    let mut cell = small_cell();
    let (obs, _) = cell.reset(1, &ResetOptions { category: Some(Category::Can), pile_size: Some(1) }).unwrap();
    let model = C2fModel::new(&C2fConfig { edge: [8, 8], point: 8, head: 8, ..Default::default() }, 0).unwrap();
    let mut policies: Vec<Box<dyn GraspPolicy>> = vec![
        Box::new(RandomPolicy::new(0)),
        Box::new(TopDownPolicy::default()),
        Box::new(AntipodalPolicy::default()),
        Box::new(C2fPolicy::new(model, Default::default())),
    ];
    let mut nan = obs.clone();
    nan.cloud[5][1] = f32::NAN;
    let mut few = obs.clone();
    few.cloud.truncate(10);
    let mut empty = obs.clone();
    empty.cloud.clear();
    for p in policies.iter_mut() {
        for (bad, needle) in [(&empty, "empty"), (&nan, "point 5"), (&few, "10 points")] {
            match p.propose(bad, cell.envelope()) {
                Err(AgentError::InvalidCloud(msg)) => assert!(msg.contains(needle), "{}: {msg:?} should mention {needle:?}", p.name()),
                other => panic!("{}: expected InvalidCloud, got {other:?}", p.name()),
            }
        }
    }
}

/// The hand's bounding ball, and its box at one pose, hold every point a collision
/// check can see: checking only the points inside gives the same answers as
/// checking the whole cloud.
#[test]
fn the_hands_bounding_ball_and_box_lose_no_collision() {
    use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
    use odip_agent::grasp::GripperShape;
    use rand::{Rng, SeedableRng};
    let params = odip_env::physics::GripperParameters::default();
    let shape = GripperShape::new(params.clone());
    let (c, r) = shape.bounding_ball(2.0 * shape.margin);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    // sparse enough that about half the poses are free
    let cloud: Vec<Point3<f32>> =
        (0..100).map(|_| Point3::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3), rng.random_range(-0.05..0.3))).collect();
    let (mut hits, mut trials) = (0, 0);
    for _ in 0..200 {
        let axis = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0f32));
        let rot = UnitQuaternion::from_scaled_axis(axis * 1.5);
        let tcp = Isometry3::from_parts(Translation3::new(rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1), rng.random_range(0.0..0.15)), rot);
        let opening = rng.random_range(0.0..params.max_opening);
        let centre = tcp * c;
        let inside: Vec<Point3<f32>> = cloud.iter().filter(|p| (*p - centre).norm() <= r).copied().collect();
        let all = shape.collides(&tcp, opening, cloud.iter());
        assert_eq!(shape.collides(&tcp, opening, inside.iter()), all, "pose {tcp:?} opening {opening}");
        // and so does the hand's box at this pose, for this opening and the widest
        let (lo, hi) = shape.world_aabb(&tcp, &[opening, params.max_opening], 2.0 * shape.margin);
        let in_box = |p: &&Point3<f32>| (0..3).all(|a| lo[a] <= p[a] && p[a] <= hi[a]);
        for o in [opening, params.max_opening] {
            assert_eq!(shape.collides(&tcp, o, cloud.iter().filter(in_box)), shape.collides(&tcp, o, cloud.iter()), "box at opening {o}");
            // every corner of the hand's boxes grown by the margin lies inside it
            for (pose, cuboid) in shape.boxes(o) {
                let h = cuboid.half_extents + Vector3::repeat(shape.margin);
                for i in 0..8 {
                    let corner = tcp
                        * (pose * Point3::new(if i & 1 == 0 { -h.x } else { h.x }, if i & 2 == 0 { -h.y } else { h.y }, if i & 4 == 0 { -h.z } else { h.z }));
                    assert!(in_box(&&corner), "a corner of the hand at opening {o} lies outside its box");
                }
            }
        }
        hits += all as usize;
        trials += 1;
        // and a point just outside the hand's boxes is inside the ball
        for (pose, cuboid) in shape.boxes(opening) {
            let corner = tcp * (pose * Point3::from(cuboid.half_extents + Vector3::repeat(shape.margin)));
            assert!((corner - centre).norm() <= r + 1e-5, "a corner of the hand lies outside the ball");
        }
    }
    assert!(hits > 10 && hits < trials, "the poses test both answers: {hits} collisions in {trials}");
}

/// The neighbour index answers as brute force does — on a pile-like cloud with
/// negative coordinates and ties on a grid, on a sparse spread (the searched
/// fallback), where fewer than k points are near — and a far-off point is no panic.
#[test]
fn the_neighbour_index_matches_brute_force() {
    use nalgebra::Point3;
    use odip_agent::grasp::CloudIndex;
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let grid: Vec<[f32; 3]> = (0..1600).map(|i| [-0.16 + 0.008 * (i % 40) as f32, -0.16 + 0.008 * (i / 40) as f32, 0.0]).collect();
    let blob: Vec<[f32; 3]> = (0..400).map(|_| [rng.random_range(-0.1..0.05), rng.random_range(-0.05..0.1), rng.random_range(0.0..0.06)]).collect();
    let sparse: Vec<[f32; 3]> = (0..300).map(|_| [rng.random_range(-30.0..30.0), rng.random_range(-30.0..30.0), rng.random_range(-1.0..1.0)]).collect();
    let far = vec![[-3e7, -3e7, 0.0], [3e7, 3e7, 0.0], [0.0, 0.0, 0.0], [0.001, 0.0, 0.0], [2.5e9, 0.0, 1.0]];
    // no points: every query is empty
    let empty = CloudIndex::new(&[], 12, Point3::new(0.0, 0.0, 0.45));
    assert_eq!(empty.aabb_points(Point3::new(-5.0, -5.0, -5.0), Point3::new(5.0, 5.0, 5.0)).count(), 0);
    // a point not finite: left out of every box, and the others are found
    let mut odd = grid.clone();
    odd.extend([[f32::NAN, 0.0, 0.0], [0.0, f32::INFINITY, 0.01], [0.01, 0.01, f32::NAN]]);
    let odd_index = CloudIndex::new(&odd, 12, Point3::new(0.0, 0.0, 0.45));
    let all = odd_index.aabb_points(Point3::new(-1.0, -1.0, -1.0), Point3::new(1.0, 1.0, 1.0)).count();
    assert_eq!(all, grid.len(), "the finite points, each once");
    // a point straight above another at a rounded distance of exactly 3 cm (0.25 ulp
    // over it in height): a neighbour, as by brute force
    let tie = vec![[0.0, 0.0, -0.025], [0.0, 0.0, f32::from_bits((0.03f32 - 0.025f32).to_bits() + 1)]];
    for cloud in [[grid.clone(), blob].concat(), sparse, far, tie] {
        let index = CloudIndex::new(&cloud, 12, Point3::new(0.0, 0.0, 0.45));
        let pts: Vec<Point3<f32>> = cloud.iter().map(|p| Point3::from(*p)).collect();
        let mut got = Vec::new();
        for (i, c) in pts.iter().enumerate().step_by(7) {
            for r in [0.005f32, 0.02, 0.03, 0.2] {
                index.radius(c, r, &mut got);
                let want: Vec<u32> = (0..pts.len() as u32).filter(|&j| (pts[j as usize] - c).norm_squared() <= r * r).collect();
                assert_eq!(got, want, "radius {r} around point {i}");
            }
            // the k nearest within 3 cm by (distance, index), as the index keeps them
            let mut d: Vec<(f32, u32)> = (0..pts.len() as u32).map(|j| ((pts[j as usize] - c).norm_squared(), j)).filter(|x| x.0 <= 0.03 * 0.03).collect();
            d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            d.truncate(12);
            let want: Vec<u32> = d.iter().map(|x| x.1).collect();
            assert_eq!(index.neighbours[i], want, "neighbours of point {i}");
            // the points of a box around it, thin, tall, empty or all-covering
            for (lo, hi) in [(-0.02f32, 0.02f32), (-0.004, 0.09), (0.01, -0.01), (-1e9, 1e9)] {
                let (lo, hi) = (c + nalgebra::Vector3::new(lo, lo / 2.0, lo * 3.0), c + nalgebra::Vector3::new(hi, hi / 2.0, hi * 3.0));
                let inside = |p: &Point3<f32>| (0..3).all(|a| lo[a] <= p[a] && p[a] <= hi[a]);
                let mut got: Vec<[u32; 3]> = index.aabb_points(lo, hi).map(|p| p.coords.map(f32::to_bits).into()).collect();
                let mut want: Vec<[u32; 3]> = pts.iter().filter(|p| inside(p)).map(|p| p.coords.map(f32::to_bits).into()).collect();
                got.sort_unstable();
                want.sort_unstable();
                assert_eq!(got, want, "box {lo:?}..{hi:?} around point {i}");
            }
        }
    }
}

/// The learned detector and the antipodal sampler keep both fingers inside the tray:
/// its walls reach the cloud only as a thin sheet of points on their inner faces, so
/// a grasp across a wall looks clear to a collision check against the cloud alone
/// (before the footprint check, the learned policy spent its attempts on such grasps
/// once a pile's last object sat in a corner or none was left in the tray). Checked
/// on two small piles and on an empty tray, where both policies put fingers beyond a
/// wall without the check.
#[test]
fn no_proposed_grasp_puts_a_finger_beyond_the_tray_walls() {
    let mut cell = small_cell();
    let shape = GripperShape::new(CellConfig::default().gripper);
    let (lim, wall_top) = (cell.envelope().xy_half, cell.envelope().wall_height);
    let model = C2fModel::shipped().expect("the shipped grasp detector");
    let mut network_only = C2fPolicy::new(C2fModel::shipped().unwrap(), CellConfig::default().gripper);
    network_only.analytic = None;
    let mut policies: Vec<Box<dyn GraspPolicy>> =
        vec![Box::new(C2fPolicy::new(model, CellConfig::default().gripper)), Box::new(network_only), Box::new(AntipodalPolicy::default())];
    let mut beyond = Vec::new();
    for (seed, cat, size) in [(2, Category::Cube, Some(1)), (9, Category::Box, Some(2))] {
        let (obs, _) = cell.reset(seed, &ResetOptions { category: Some(cat), pile_size: size }).unwrap();
        for p in policies.iter_mut() {
            let cands = p.propose(&obs, cell.envelope()).unwrap();
            assert!(!cands.is_empty(), "{}: no candidate for an object in the open", p.name());
            for c in &cands {
                if !shape.clear_of_walls(&action_pose(&c.action), c.action.width, lim, wall_top) {
                    beyond.push(format!("{} on pile {seed}: TCP {:?}", p.name(), c.action.position));
                }
            }
        }
    }
    // an empty tray, once its only cube is picked: nothing to grasp but the walls' sheets
    let (obs, _) = cell.reset(2, &ResetOptions { category: Some(Category::Cube), pile_size: Some(1) }).unwrap();
    let first = policies[0].propose(&obs, cell.envelope()).unwrap();
    let out = cell.step(&first[0].action).unwrap();
    assert!(out.info.grasp_success && out.terminated, "the learned policy's best grasp should pick a lone cube");
    for p in policies.iter_mut() {
        for c in p.propose(&out.observation, cell.envelope()).unwrap() {
            if !shape.clear_of_walls(&action_pose(&c.action), c.action.width, lim, wall_top) {
                beyond.push(format!("{} on the empty tray: TCP {:?}", p.name(), c.action.position));
            }
        }
    }
    assert!(beyond.is_empty(), "grasps with a finger beyond a wall:\n{}", beyond.join("\n"));
}

/// The wall check itself: a top-down hand in the open, across a wall, across a wall but
/// high enough to pass over the wall's top, and a tilted hand whose path crosses a wall.
#[test]
fn a_finger_over_a_wall_is_only_allowed_above_its_top() {
    let shape = GripperShape::new(CellConfig::default().gripper);
    let env = ReachEnvelope::default();
    let (lim, top) = (env.xy_half, env.wall_height);
    let at = |x: f32, z: f32, yaw: f32, width: f32| action_pose(&GorAction::top_down(x, 0.0, z, yaw, width));
    // closing along x at the centre of the tray
    assert!(shape.clear_of_walls(&at(0.0, 0.02, 0.0, 0.085), 0.085, lim, top));
    // 2 cm from the +x wall, closing along x: the outer finger comes down behind the wall
    assert!(!shape.clear_of_walls(&at(lim - 0.02, 0.02, 0.0, 0.085), 0.085, lim, top));
    // the same spot closing along y (fingers parallel to the wall): clear of it
    assert!(shape.clear_of_walls(&at(lim - 0.02, 0.02, std::f32::consts::FRAC_PI_2, 0.03), 0.03, lim, top));
    // across the wall but with the fingertips above its top: allowed
    let tip = CellConfig::default().gripper.tip_beyond_tcp;
    assert!(shape.clear_of_walls(&at(lim - 0.02, top + tip + 0.005, 0.0, 0.085), 0.085, lim, top));
    // the same a centimetre lower: the tips would strike the wall's top
    assert!(!shape.clear_of_walls(&at(lim - 0.02, top + tip - 0.01, 0.0, 0.085), 0.085, lim, top));
    // a hand tilted 45° that comes in over the +x wall (closing along the wall): every
    // corner beyond the wall's plane is above its top, but the swept boxes cross the
    // plane below it, so only the edge crossings find the wall in the path
    let tilted = |dir: f32| {
        let approach = Vector3::new(-dir, 0.0, -1.0).normalize();
        Isometry3::from_parts(Translation3::new(lim - 0.03, 0.0, 0.02), rotation_from_axes(&approach, &Vector3::y()))
    };
    let pose = tilted(1.0);
    let beyond_low = shape.boxes(0.03)[..2].iter().any(|(b, c)| {
        box_corners(b, &c.half_extents).iter().any(|q| {
            let q = pose * q;
            q.x > lim && q.z < top
        })
    });
    assert!(!beyond_low, "the case is meant for the edge crossings: no corner beyond the wall is low");
    assert!(!shape.clear_of_walls(&pose, 0.03, lim, top));
    // the same hand coming in from the tray's side, away from the wall: clear
    assert!(shape.clear_of_walls(&tilted(-1.0), 0.03, lim, top));
}

/// The learned policy's antipodal pairs go through the same checks as its decoded grasps
/// and are ranked by the same quality heads: with nothing decoded (`decode` 0), `c2f`
/// proposes nothing and `learned` proposes the sampler's pairs, each clear of the cloud
/// and the walls, scored by the heads (probabilities plus the pairs' bonus, best first);
/// with the default bonus the pairs rank above the decoded grasps.
#[test]
fn the_learned_policy_ranks_antipodal_pairs_with_its_quality_heads() {
    let mut cell = small_cell();
    let gripper = CellConfig::default().gripper;
    let shape = GripperShape::new(gripper.clone());
    let (lim, wall_top) = (cell.envelope().xy_half, cell.envelope().wall_height);
    let model = C2fModel::shipped().expect("the shipped grasp detector");
    let (obs, _) = cell.reset(9, &ResetOptions { category: Some(Category::Box), pile_size: Some(3) }).unwrap();
    let mut learned = C2fPolicy::new(model, gripper.clone());
    let full = learned.propose(&obs, cell.envelope()).unwrap();
    learned.decode = 0;
    let mut network_only = C2fPolicy::new(C2fModel::shipped().unwrap(), gripper);
    network_only.analytic = None;
    network_only.decode = 0;
    assert_eq!(network_only.name(), "c2f");
    assert!(network_only.propose(&obs, cell.envelope()).unwrap().is_empty(), "c2f with nothing decoded should propose nothing");
    let pairs = learned.propose(&obs, cell.envelope()).unwrap();
    assert!(!pairs.is_empty(), "no antipodal pair on three boxes in the open");
    let cloud: Vec<nalgebra::Point3<f32>> = obs.cloud.iter().map(|p| nalgebra::Point3::new(p[0], p[1], p[2])).collect();
    for c in &pairs {
        let pose = action_pose(&c.action);
        assert!(!shape.collides(&pose, c.action.width, cloud.iter()), "pair grasp at {:?} hits the cloud", c.action.position);
        assert!(shape.clear_of_walls(&pose, c.action.width, lim, wall_top), "pair grasp at {:?} crosses a wall", c.action.position);
        let p = c.score - learned.pair_bonus;
        assert!(p > 0.0 && p < 1.0, "score {} is not a quality head's probability plus the pairs' bonus", c.score);
    }
    assert!(pairs.windows(2).all(|w| w[0].score >= w[1].score), "pair grasps are not ranked best first");
    // with its decoded grasps back, the pairs still rank first (their bonus), the best the same
    assert_eq!(full[0].score, pairs[0].score, "decoding more grasps changed the best pair's score");
    // and with no bonus, the decoded grasps and the pairs compete on the heads alone
    learned.decode = 1000;
    learned.pair_bonus = 0.0;
    let plain = learned.propose(&obs, cell.envelope()).unwrap();
    assert!(plain.iter().all(|c| c.score > 0.0 && c.score < 1.0), "with no bonus every score is a probability");
    assert!(plain[0].score >= pairs[0].score - odip_agent::grasp::PAIR_BONUS, "decoding more grasps lowered the best probability");
}

/// Every built-in name makes the policy it names (the name a run's report records), and
/// an unknown one is an error that lists the known names.
#[test]
fn builtin_policies_are_made_by_name() {
    let gripper = CellConfig::default().gripper;
    for name in odip_agent::grasp::BUILTIN {
        let p = odip_agent::grasp::builtin(name, None, &gripper, 0).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(p.name(), name);
    }
    match odip_agent::grasp::builtin("c2f-fast", None, &gripper, 0) {
        Err(e @ AgentError::UnknownPolicy(_)) => {
            let msg = e.to_string();
            assert!(msg.contains("\"c2f-fast\"") && msg.contains("learned, c2f"), "{msg}");
        }
        Err(other) => panic!("expected UnknownPolicy, got {other}"),
        Ok(p) => panic!("an unknown name made the policy {}", p.name()),
    }
}

/// The policies spread their per-point and per-grasp work over rayon's threads (and the
/// C2F network's products over blocks of rows): a proposal must not depend on how many
/// there are. The learned and antipodal policies on a dense pile, on a pool of one thread
/// and of three, propose the same grasps to the bit.
#[test]
fn proposals_are_the_same_on_any_number_of_threads() {
    let mut cell = small_cell();
    let gripper = CellConfig::default().gripper;
    let (obs, _) = cell.reset(4, &ResetOptions { category: Some(Category::Bottle), pile_size: None }).unwrap();
    let bits = |cands: Vec<GraspCandidate>| -> Vec<u32> {
        cands
            .iter()
            .flat_map(|c| c.action.position.iter().chain(&c.action.orientation).chain([&c.action.width, &c.score]).map(|v| v.to_bits()).collect::<Vec<_>>())
            .collect()
    };
    let envelope = *cell.envelope();
    let on = |threads: usize, policy: &mut (dyn GraspPolicy + Send)| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| bits(policy.propose(&obs, &envelope).unwrap()))
    };
    let mut learned = C2fPolicy::new(C2fModel::shipped().unwrap(), gripper.clone());
    let mut antipodal = AntipodalPolicy::new(gripper);
    for policy in [&mut learned as &mut (dyn GraspPolicy + Send), &mut antipodal] {
        let one = on(1, policy);
        assert!(!one.is_empty(), "{}: no grasp proposed on a dense pile", policy.name());
        assert_eq!(one, on(3, policy), "{}: the proposals differ between one thread and three", policy.name());
    }
}
