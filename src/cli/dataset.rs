#[derive(clap::Args)]
pub struct DatasetArgs {}
pub fn run(_a: DatasetArgs) -> anyhow::Result<()> { anyhow::bail!("not yet") }
