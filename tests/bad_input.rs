//! Every kind of bad input gets an error naming the field and the value, and
//! leaves the cell exactly as it was: the next valid step gives the same
//! outcome as in a cell that never saw the bad input.

mod common;
use odip_env::{Category, Cell, CellConfig, EnvError, GorAction, ResetOptions};

fn bad_actions(good: &GorAction) -> Vec<(GorAction, &'static str, &'static str)> {
    let mut v = Vec::new();
    let mut a = good.clone();
    a.position[0] = f32::NAN;
    v.push((a, "action.position[0]", "NaN"));
    let mut a = good.clone();
    a.position[1] = 0.5;
    v.push((a, "action.position[1]", "0.5"));
    let mut a = good.clone();
    a.position[2] = -0.2;
    v.push((a, "action.position[2]", "-0.2"));
    let mut a = good.clone();
    a.width = 0.0;
    v.push((a, "action.width", "0"));
    let mut a = good.clone();
    a.width = 0.09;
    v.push((a, "action.width", "0.09"));
    let mut a = good.clone();
    a.width = f32::INFINITY;
    v.push((a, "action.width", "inf"));
    let mut a = good.clone();
    a.orientation = [0.0; 4];
    v.push((a, "action.orientation", "[0.0, 0.0, 0.0, 0.0]"));
    // approach from below the horizon: 120° from straight down
    let mut a = good.clone();
    let q = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), 60f32.to_radians());
    a.orientation = [q.w, q.i, q.j, q.k];
    v.push((a, "action.orientation", "["));
    let a = good.clone().with_release(2.0, 0.0);
    v.push((a, "action.release[0]", "2"));
    let a = good.clone().with_release(0.7, f32::NAN);
    v.push((a, "action.release[1]", "NaN"));
    v
}

#[test]
fn bad_actions_error_and_leave_the_state_unchanged() {
    let mut cell = Cell::new(common::small_config()).unwrap();
    let mut twin = Cell::new(common::small_config()).unwrap();
    let (obs, _) = cell.reset(3, &ResetOptions::default()).unwrap();
    twin.reset(3, &ResetOptions::default()).unwrap();
    let good = common::policy_action(&cell, &obs, 0).unwrap();
    for (bad, field, value) in bad_actions(&good) {
        match cell.step(&bad) {
            Err(EnvError::InvalidValue { field: f, value: v, .. }) => {
                assert_eq!(f, field);
                assert!(v.starts_with(value), "{field}: value {v:?} should start with {value:?}");
            }
            other => panic!("{field}: expected InvalidValue, got {:?}", other.map(|o| o.reward)),
        }
    }
    let a = cell.step(&good).unwrap();
    let b = twin.step(&good).unwrap();
    assert!(a.observation.udo_rgb == b.observation.udo_rgb, "a rejected action changed the N-table");
    assert!(a.observation.moa_rgb == b.observation.moa_rgb, "a rejected action changed the B-table");
    assert_eq!(a.reward, b.reward);
}

#[test]
fn step_before_reset_is_a_state_error() {
    let mut cell = Cell::new(common::small_config()).unwrap();
    let err = cell.step(&GorAction::top_down(0.0, 0.0, 0.02, 0.0, 0.05)).unwrap_err();
    assert!(matches!(err, EnvError::State(_)), "{err}");
}

#[test]
fn unknown_category_names_the_value_and_lists_known_ones() {
    let err = Category::from_name("teapot").unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("teapot") && msg.contains("bottle"), "{msg}");
}

#[test]
fn invalid_configs_name_the_field() {
    let cases: Vec<(CellConfig, &str)> = vec![
        (CellConfig { image_size: 0, ..Default::default() }, "config.image_size"),
        (CellConfig { support_views: 0, ..Default::default() }, "config.support_views"),
        (CellConfig { categories: vec![], ..Default::default() }, "config.categories"),
        (CellConfig { categories: vec![odip_env::objects::Category::Cube, odip_env::objects::Category::Egg], ..Default::default() }, "config.categories"),
        (CellConfig { pile_size: Some((5, 2)), ..Default::default() }, "config.pile_size"),
        (CellConfig { base_objects: (3, 9), ..Default::default() }, "config.base_objects"),
        (CellConfig { physics: odip_env::physics::PhysicsParameters { dt: f32::NAN, ..Default::default() }, ..Default::default() }, "config.physics.dt"),
        (
            CellConfig { gripper: odip_env::physics::GripperParameters { finger_force: -1.0, ..Default::default() }, ..Default::default() },
            "config.gripper.finger_force",
        ),
    ];
    for (cfg, field) in cases {
        match Cell::new(cfg) {
            Err(EnvError::InvalidValue { field: f, .. }) => assert_eq!(f, field),
            Err(e) => panic!("{field}: wrong error {e}"),
            Ok(_) => panic!("{field}: accepted"),
        }
    }
    // A pretraining-only shape is refused by name.
    let egg = CellConfig { categories: vec![odip_env::objects::Category::Egg], ..Default::default() };
    let msg = Cell::new(egg).err().expect("egg accepted").to_string();
    assert!(msg.contains("egg") && msg.contains("pretraining-only"), "{msg}");
}

#[test]
fn bad_reset_options_error_and_keep_the_episode() {
    let mut cell = Cell::new(common::small_config()).unwrap();
    let (obs, _) = cell.reset(4, &ResetOptions::default()).unwrap();
    let err = cell.reset(5, &ResetOptions { category: None, pile_size: Some(0) }).unwrap_err();
    assert!(err.to_string().contains("options.pile_size"), "{err}");
    let err = cell.reset(5, &ResetOptions { category: Some(Category::Torus), pile_size: None }).unwrap_err();
    assert!(err.to_string().contains("options.category"), "{err}");
    // the episode of seed 4 goes on
    let a = common::policy_action(&cell, &obs, 0).unwrap();
    assert!(cell.step(&a).is_ok());
}
