//! A short real-data run: `train_quick TRAIN_DIR TEST_DIR query_size steps` trains both
//! detectors and prints their COCO tables on TEST_DIR (supports: 3 GT crops per category
//! of TRAIN_DIR).
use odip_agent::detect::{evaluate_on, train_conventional_on, train_fsod_on, DetectorConfig, ImageSet, SupportSet, TrainConfig};

fn main() -> odip_agent::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    let (train, test) = (ImageSet::load(&a[1])?, ImageSet::load(&a[2])?);
    let size: usize = a[3].parse().unwrap();
    let steps: usize = a[4].parse().unwrap();
    let cfg = TrainConfig { model: DetectorConfig { query_size: size, ..Default::default() }, steps, ..Default::default() };
    let (fsod, r) = train_fsod_on(&cfg, &train)?;
    let sup = SupportSet::sample(&train, 3, cfg.model.support_size, 6.0, 0);
    let e = evaluate_on(&fsod, &test, Some(&sup))?;
    println!("fsod {steps} steps {:.0}s loss {:.3} -> {:.3}\n{}", r.seconds, r.losses[0], r.losses[steps - 1], e.summary.table());
    let (conv, r) = train_conventional_on(&TrainConfig { steps: steps / 2, ..cfg.clone() }, &train)?;
    let e = evaluate_on(&conv, &test, None)?;
    println!("conventional {} steps {:.0}s loss {:.3} -> {:.3}\n{}", steps / 2, r.seconds, r.losses[0], r.losses.last().unwrap(), e.summary.table());
    Ok(())
}
