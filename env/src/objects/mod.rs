//! Object categories and their procedural models.
//!
//! Twelve categories ([`Category`]): the four *novel* ones the agent learns by
//! Grasp–Observe–Release — cube, can, box, bottle — shaped and proportioned
//! after their YCB models (a painted wooden toy block, the tomato soup can, the
//! gelatin / pudding boxes, the mustard bottle), scaled so that each fits the
//! 8.5 cm gripper across at least one axis and 16–22 of one category make one
//! dense pile on a ~20 × 20 cm area; and eight *base* categories (sphere, torus,
//! cone, pyramid, capsule, mug, bowl, hex prism) for pretraining, each with a
//! palette of its own. Eight *extra* shapes (`extra.rs`) exist only for
//! pretraining on 16 categories; the cell never shows them. See `novel.rs`,
//! `base.rs` and `extra.rs` for every dimension.
//!
//! [`build_model`] gives a category's [`ObjectModel`]: palette variants of one
//! closed, CCW-outward mesh (≤ 1,500 triangles, metres, origin at the AABB
//! centre), convex collision parts and a density. [`sample_style`] draws one
//! instance's scale, variant and tint; [`load_obj`] reads a user's OBJ file.
//!
//! The procedural universe (`universe.rs`) generates thousands more categories
//! ([`Category::Universe`]) from five shape families for pretraining, painted per
//! instance from one shared appearance bank (`appearance.rs`) and checked against
//! the novelty rule (`novelty.rs`) that keeps them away from the novel four.
mod appearance;
mod base;
mod category;
mod extra;
mod mesh;
mod model;
mod novel;
mod novelty;
mod obj;
mod shapes;
mod style;
mod universe;

pub use appearance::{owned_looks, Appearance, Layout, Looks};
pub use category::Category;
pub use category::UNIVERSE_COCO_BASE;
pub use mesh::{Mesh, Vertex};
pub use model::{build_model, ObjectModel};
pub use novelty::{voxels_of, NoveltyRule, Rejection, Voxels};
pub use obj::load_obj;
pub use shapes::{CHECKER, DOTS, NOISE, PLAIN, SPECKLE, STRIPES, WOOD};
pub use style::{sample_style, InstanceStyle};
pub use universe::{spec as universe_spec, Family, Shape, UniverseSpec};
