//! `odip`: the command-line front of the ODIP cell.
use clap::{Parser, Subcommand};

mod cli;

#[derive(Parser)]
#[command(name = "odip", version, about = "ODIP: a robot cell that teaches a detector new objects by Grasp-Observe-Release")]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job: ODIP's staged self-training with baselines, ablation and report (resumable).
    Run(cli::run::RunArgs),
    /// Run one episode with the top-down policy and write a contact sheet PNG.
    Demo(cli::demo::DemoArgs),
    /// Generate a COCO dataset (annotations.json + images/).
    Dataset(cli::dataset::DatasetArgs),
    /// Measure physics, rendering and GOR throughput.
    Bench(cli::bench::BenchArgs),
    /// Train a detector (fsod or conventional) on a dataset folder and write a checkpoint.
    TrainDetector(cli::detector::TrainArgs),
    /// Score a detector checkpoint on a dataset folder (COCO AP), write detections and drawings.
    Eval(cli::detector::EvalArgs),
    /// Record executed grasp trials (cloud, grasp, success) on dense piles.
    GraspData(cli::grasp::GraspDataArgs),
    /// Train the learned coarse-to-fine grasp detector on recorded trials.
    TrainGrasp(cli::grasp::TrainGraspArgs),
    /// Measure grasp policies on dense piles, per category, with proposal pictures.
    GraspEval(cli::grasp::GraspEvalArgs),
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    odip_agent::keep_freed_memory();
    // Before any thread or candle op: candle's element-wise workers park sooner
    // (`short_candle_spin`; timings only).
    odip_agent::short_candle_spin();
    // Commands whose heavy work this thread drives, one parallel region after another,
    // work from inside rayon's pool (`drive_global_pool`). Not `run`: its training lanes
    // are threads of their own, and it keeps candle on one thread.
    if matches!(args.command, Command::TrainDetector(_) | Command::Eval(_) | Command::GraspEval(_)) {
        odip_agent::drive_global_pool();
    }
    match args.command {
        Command::Run(a) => cli::run::run(a),
        Command::Demo(a) => cli::demo::run(a),
        Command::Dataset(a) => cli::dataset::run(a),
        Command::Bench(a) => cli::bench::run(a),
        Command::TrainDetector(a) => cli::detector::train(a),
        Command::Eval(a) => cli::detector::eval(a),
        Command::GraspData(a) => cli::grasp::data(a),
        Command::TrainGrasp(a) => cli::grasp::train(a),
        Command::GraspEval(a) => cli::grasp::eval(a),
    }
}
