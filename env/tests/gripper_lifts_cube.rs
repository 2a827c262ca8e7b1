//! A top-down grasp on an isolated 2.9 cm cube must lift it by finger friction
//! alone: the fingers are force-limited motors, the palm is kinematic, and the
//! cube ends the lift between the pads, 15 cm up.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use odip_env::physics::{Gripper, GripperParameters, PhysicsParameters, PhysicsWorld};

fn cube_points(h: f32) -> Vec<Point3<f32>> {
    let mut v = Vec::new();
    for x in [-h, h] {
        for y in [-h, h] {
            for z in [-h, h] {
                v.push(Point3::new(x, y, z));
            }
        }
    }
    v
}

#[test]
fn gripper_lifts_isolated_cube() {
    let mut world = PhysicsWorld::new(PhysicsParameters::default());
    world.add_fixed_box(Point3::new(0.0, 0.0, -0.05), Vector3::new(0.3, 0.3, 0.05));
    let cube = world.add_object(&[cube_points(0.0145)], &Vector3::new(1.0, 1.0, 1.0), 600.0, Isometry3::translation(0.0, 0.0, 0.0145)).unwrap();
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f32::consts::PI);
    let grasp = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.0145), down);
    let pre = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.12), down);
    let g = Gripper::spawn(&mut world, GripperParameters::default(), pre);
    let dt = world.params.dt;
    // approach
    let n = (0.4 / dt) as usize;
    for k in 1..=n {
        let t = k as f32 / n as f32;
        g.drive_to(&mut world, pre.lerp_slerp(&grasp, t));
        world.step();
    }
    g.command_opening(&mut world, 0.0);
    for _ in 0..(0.3 / dt) as usize {
        g.drive_to(&mut world, grasp);
        world.step();
    }
    let opening_closed = g.opening(&world);
    let lifted = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.1645), down);
    let n = (0.5 / dt) as usize;
    for k in 1..=n {
        let t = k as f32 / n as f32;
        g.drive_to(&mut world, grasp.lerp_slerp(&lifted, t));
        world.step();
    }
    for _ in 0..(0.2 / dt) as usize {
        g.drive_to(&mut world, lifted);
        world.step();
    }
    let z = world.pose(cube).unwrap().translation.vector.z;
    eprintln!("closed opening {opening_closed:.4}, cube z {z:.4}, held {:?}", g.held_body(&world));
    assert!((opening_closed - 0.029).abs() < 0.003, "pads should rest on the 2.9 cm cube, gap {opening_closed}");
    assert!(z > 0.14, "cube should be lifted with the hand, z = {z}");
    assert_eq!(g.held_body(&world), Some(cube));
}
