//! The command line's closed sets of names as clap `ValueEnum`s: a wrong value is
//! refused by clap with the list of right ones, and each maps to the name the library
//! takes (and the run's `meta.command` records), unchanged.

/// `odip dataset KIND`.
#[derive(clap::ValueEnum, Clone, Copy, PartialEq, Eq, Debug)]
pub enum DatasetName {
    #[value(name = "ycb2d")]
    Ycb2d,
    #[value(name = "dense-ycb2d")]
    DenseYcb2d,
    #[value(name = "finetune")]
    Finetune,
    #[value(name = "base")]
    Base,
    /// The base categories and the eight extra shapes.
    #[value(name = "pretrain")]
    Pretrain,
    /// Generated categories (--categories, --first, --owned-looks).
    #[value(name = "universe")]
    Universe,
}

/// `odip run --preset`.
#[derive(clap::ValueEnum, Clone, Copy, PartialEq, Eq, Debug)]
pub enum PresetName {
    #[value(name = "smoke")]
    Smoke,
    #[value(name = "quick")]
    Quick,
    #[value(name = "paper")]
    Paper,
}

/// A built-in grasp policy (`odip_agent::grasp::builtin`).
#[derive(clap::ValueEnum, Clone, Copy, PartialEq, Eq, Debug)]
pub enum PolicyName {
    #[value(name = "random")]
    Random,
    #[value(name = "top-down")]
    TopDown,
    #[value(name = "antipodal")]
    Antipodal,
    /// C2F's grasps and antipodal pairs ranked by its quality heads.
    #[value(name = "learned")]
    Learned,
    /// C2F's grasps alone.
    #[value(name = "c2f")]
    C2f,
}

/// How `odip grasp-data --learned` proposes.
#[derive(clap::ValueEnum, Clone, Copy, PartialEq, Eq, Debug)]
pub enum LearnedProposals {
    /// Its decoded grasps and antipodal pairs, ranked by its quality heads.
    #[value(name = "learned")]
    Learned,
    /// Its decoded grasps alone.
    #[value(name = "c2f")]
    C2f,
}

/// The name clap parses, which is the library's name too.
pub fn name(v: impl clap::ValueEnum) -> String {
    v.to_possible_value().expect("no value of these enums is skipped").get_name().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::ValueEnum;

    #[test]
    fn every_name_is_the_librarys() {
        let all = |v: &[PolicyName]| v.iter().map(|&p| name(p)).collect::<Vec<_>>();
        assert_eq!(all(PolicyName::value_variants()), odip_agent::grasp::BUILTIN);
        assert_eq!(PresetName::value_variants().iter().map(|&p| name(p)).collect::<Vec<_>>(), odip_agent::selftrain::Preset::NAMES);
        for &d in DatasetName::value_variants() {
            if d != DatasetName::Universe {
                assert_eq!(odip_env::dataset::DatasetKind::from_name(&name(d)).unwrap().name(), name(d));
            }
        }
    }
}
