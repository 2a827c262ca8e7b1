//! The object categories: the twelve of the cell, and eight more for pretraining.
//!
//! Four *novel* categories (cube, can, box, bottle — the paper's order) are the
//! objects the agent must learn by Grasp–Observe–Release; the eight *base*
//! categories are the ones a detector is pretrained on and the B-table holds.
//! Eight *extra* shapes (egg, spinning top, dome, tri prism, gem, spool, arch,
//! star) exist only for pretraining on more categories (`odip dataset pretrain`):
//! they never appear in the cell, its piles or the test sets.
//!
//! Beyond the twenty named ones, [`Category::Universe`] names the generated
//! categories of the procedural universe (`super::universe`): `u0000` to
//! `u4095`, each a frozen shape specification, for pretraining a detector on
//! many categories (`odip dataset universe`).

use std::sync::OnceLock;

use crate::error::{EnvError, Result};

/// An object category. Serialised as its snake-case [`Category::name`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Category {
    Cube,
    Can,
    Box,
    Bottle,
    Sphere,
    Torus,
    Cone,
    Pyramid,
    Capsule,
    Mug,
    Bowl,
    HexPrism,
    Egg,
    Top,
    Dome,
    TriPrism,
    Gem,
    Spool,
    Arch,
    Star,
    /// A generated category of the procedural universe, `0..Category::UNIVERSE_SIZE`
    /// (named `u0042`; its shape is [`super::universe::spec`] of the id).
    Universe(u16),
}

/// The first COCO id of the universe's categories (`u0000` is 1000).
pub const UNIVERSE_COCO_BASE: u32 = 1000;

fn universe_names() -> &'static [String] {
    static NAMES: OnceLock<Vec<String>> = OnceLock::new();
    NAMES.get_or_init(|| (0..Category::UNIVERSE_SIZE).map(|i| format!("u{i:04}")).collect())
}

impl serde::Serialize for Category {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> serde::Deserialize<'de> for Category {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Category, D::Error> {
        let name = <std::borrow::Cow<'de, str>>::deserialize(d)?;
        // exact names only, as the derived form accepted
        Category::from_name(&name).ok().filter(|c| c.name() == name).ok_or_else(|| {
            serde::de::Error::custom(format!(
                "unknown category {name:?}: expected one of {} or u0000..u{:04}",
                Category::EVERY.map(Category::name).join(", "),
                Category::UNIVERSE_SIZE - 1
            ))
        })
    }
}

impl Category {
    /// The novel categories, in the paper's order.
    pub const NOVEL: [Category; 4] = [Category::Cube, Category::Can, Category::Box, Category::Bottle];

    /// The base (pretraining) categories.
    pub const BASE: [Category; 8] =
        [Category::Sphere, Category::Torus, Category::Cone, Category::Pyramid, Category::Capsule, Category::Mug, Category::Bowl, Category::HexPrism];

    /// The pretraining-only shapes: never in the cell or the test sets.
    pub const EXTRA: [Category; 8] =
        [Category::Egg, Category::Top, Category::Dome, Category::TriPrism, Category::Gem, Category::Spool, Category::Arch, Category::Star];

    /// Every category: [`Category::ALL`] then [`Category::EXTRA`], in COCO id order.
    pub const EVERY: [Category; 20] = {
        let mut out = [Category::Cube; 20];
        let mut i = 0;
        while i < 20 {
            out[i] = if i < 12 { Category::ALL[i] } else { Category::EXTRA[i - 12] };
            i += 1;
        }
        out
    };

    /// The cell's categories: [`Category::NOVEL`] then [`Category::BASE`].
    pub const ALL: [Category; 12] = [
        Category::Cube,
        Category::Can,
        Category::Box,
        Category::Bottle,
        Category::Sphere,
        Category::Torus,
        Category::Cone,
        Category::Pyramid,
        Category::Capsule,
        Category::Mug,
        Category::Bowl,
        Category::HexPrism,
    ];

    /// How many generated categories the universe holds (`u0000` to `u4095`).
    pub const UNIVERSE_SIZE: u16 = 4096;

    /// The snake-case name (`"cube"`, `"hex_prism"`, `"u0042"`), as in configs and datasets.
    pub fn name(self) -> &'static str {
        match self {
            Category::Universe(i) => universe_names().get(i as usize).map(String::as_str).unwrap_or("u????"),
            Category::Cube => "cube",
            Category::Can => "can",
            Category::Box => "box",
            Category::Bottle => "bottle",
            Category::Sphere => "sphere",
            Category::Torus => "torus",
            Category::Cone => "cone",
            Category::Pyramid => "pyramid",
            Category::Capsule => "capsule",
            Category::Mug => "mug",
            Category::Bowl => "bowl",
            Category::HexPrism => "hex_prism",
            Category::Egg => "egg",
            Category::Top => "top",
            Category::Dome => "dome",
            Category::TriPrism => "tri_prism",
            Category::Gem => "gem",
            Category::Spool => "spool",
            Category::Arch => "arch",
            Category::Star => "star",
        }
    }

    /// Parses a [`Category::name`] (surrounding whitespace and case are ignored).
    /// An unknown name gives [`EnvError::UnknownCategory`] listing the known names.
    pub fn from_name(name: &str) -> Result<Category> {
        let wanted = name.trim().to_ascii_lowercase();
        let universe = wanted
            .strip_prefix('u')
            .filter(|d| d.len() == 4 && d.bytes().all(|b| b.is_ascii_digit()))
            .and_then(|d| d.parse::<u16>().ok())
            .filter(|&i| i < Category::UNIVERSE_SIZE)
            .map(Category::Universe);
        universe.or_else(|| Category::EVERY.into_iter().find(|c| c.name() == wanted)).ok_or_else(|| EnvError::UnknownCategory {
            name: name.to_string(),
            known: format!("{}, or a universe category u0000 to u{:04}", Category::EVERY.map(Category::name).join(", "), Category::UNIVERSE_SIZE - 1),
        })
    }

    /// Universe category `id`; an id at or beyond [`Category::UNIVERSE_SIZE`] is an error
    /// naming it.
    pub fn universe(id: u32) -> Result<Category> {
        if id < Category::UNIVERSE_SIZE as u32 {
            Ok(Category::Universe(id as u16))
        } else {
            Err(EnvError::invalid("universe category", id, format!("must be below {}", Category::UNIVERSE_SIZE)))
        }
    }

    /// Whether this is a generated category of the universe.
    pub fn is_universe(self) -> bool {
        matches!(self, Category::Universe(_))
    }

    /// Whether this is one of the four novel categories.
    pub fn is_novel(self) -> bool {
        Category::NOVEL.contains(&self)
    }

    /// Whether this is one of the pretraining-only [`Category::EXTRA`] shapes.
    pub fn is_extra(self) -> bool {
        Category::EXTRA.contains(&self)
    }

    /// The COCO category id: the 1-based position in [`Category::EVERY`] (stable:
    /// the cell's twelve are 1–12); universe category `i` is `1000 + i`.
    pub fn coco_id(self) -> u32 {
        if let Category::Universe(i) = self {
            return UNIVERSE_COCO_BASE + i as u32;
        }
        Category::EVERY.iter().position(|&c| c == self).map(|i| i as u32 + 1).unwrap_or(0)
    }

    /// The category of a COCO id ([`Category::coco_id`]'s inverse), if it names one.
    pub fn from_coco_id(id: u32) -> Option<Category> {
        if id >= UNIVERSE_COCO_BASE {
            return Category::universe(id - UNIVERSE_COCO_BASE).ok();
        }
        Category::EVERY.get((id as usize).checked_sub(1)?).copied()
    }

    /// How many objects of this category a dense N-table pile holds, inclusive
    /// `(min, max)`. Small novel objects make bigger piles.
    pub fn dense_pile_range(self) -> (usize, usize) {
        match self {
            Category::Cube => (20, 22),
            Category::Can => (18, 20),
            Category::Box | Category::Bottle => (16, 18),
            _ => (12, 16),
        }
    }
}

impl std::fmt::Display for Category {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for c in Category::EVERY {
            assert_eq!(Category::from_name(c.name()).unwrap(), c);
            assert_eq!(c.to_string(), c.name());
            let json = serde_json::to_string(&c).unwrap();
            assert_eq!(json, format!("\"{}\"", c.name()));
            assert_eq!(serde_json::from_str::<Category>(&json).unwrap(), c);
        }
        assert_eq!(Category::from_name(" Hex_Prism ").unwrap(), Category::HexPrism);
    }

    #[test]
    fn unknown_name_lists_known() {
        let err = Category::from_name("teapot").unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, EnvError::UnknownCategory { .. }));
        assert!(msg.contains("teapot"), "{msg}");
        for c in Category::EVERY {
            assert!(msg.contains(c.name()), "{msg}");
        }
    }

    #[test]
    fn coco_ids_unique_and_lists_consistent() {
        let mut ids: Vec<u32> = Category::EVERY.iter().map(|c| c.coco_id()).collect();
        ids.sort();
        assert_eq!(ids, (1..=20).collect::<Vec<_>>());
        assert_eq!(&Category::EVERY[..12], &Category::ALL[..]);
        assert_eq!(&Category::EVERY[12..], &Category::EXTRA[..]);
        assert!(Category::EXTRA.iter().all(|c| c.is_extra() && !c.is_novel()));
        assert!(Category::ALL.iter().all(|c| !c.is_extra()));
        assert_eq!(Category::Cube.coco_id(), 1);
        assert_eq!(Category::HexPrism.coco_id(), 12);
        assert_eq!(Category::Star.coco_id(), 20);
        assert_eq!(&Category::ALL[..4], &Category::NOVEL[..]);
        assert_eq!(&Category::ALL[4..], &Category::BASE[..]);
        assert!(Category::NOVEL.iter().all(|c| c.is_novel()));
        assert!(Category::BASE.iter().all(|c| !c.is_novel()));
    }

    #[test]
    fn universe_categories_are_named_numbered_and_bounded() {
        let c = Category::Universe(42);
        assert_eq!(c.name(), "u0042");
        assert_eq!(Category::from_name("U0042").unwrap(), c);
        assert_eq!(c.coco_id(), 1042);
        assert_eq!(Category::from_coco_id(1042), Some(c));
        assert_eq!(Category::from_coco_id(3), Some(Category::Box));
        assert_eq!(Category::from_coco_id(0), None);
        assert_eq!(serde_json::to_string(&c).unwrap(), "\"u0042\"");
        assert_eq!(serde_json::from_str::<Category>("\"u0042\"").unwrap(), c);
        assert!(serde_json::from_str::<Category>("\"u4096\"").is_err());
        assert!(serde_json::from_str::<Category>("\"Cube\"").is_err(), "serialised names are exact");
        assert!(Category::from_name("u4096").is_err() && Category::from_name("u42").is_err());
        let e = Category::universe(5000).unwrap_err().to_string();
        assert!(e.contains("5000") && e.contains("4096"), "{e}");
        assert!(c.is_universe() && !c.is_novel() && !c.is_extra());
        assert_eq!(c.dense_pile_range(), (12, 16));
    }

    #[test]
    fn pile_ranges() {
        assert_eq!(Category::Cube.dense_pile_range(), (20, 22));
        assert_eq!(Category::Can.dense_pile_range(), (18, 20));
        assert_eq!(Category::Box.dense_pile_range(), (16, 18));
        assert_eq!(Category::Bottle.dense_pile_range(), (16, 18));
        for c in Category::BASE {
            assert_eq!(c.dense_pile_range(), (12, 16));
        }
    }
}
