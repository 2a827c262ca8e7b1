//! Exporting a COCO dataset: 8 dense-ycb2d images to `out/example-dataset`,
//! then reading the annotations back and checking them.
//!
//! `cargo run --release --example export_dataset`

use odip_env::dataset::{generate, CocoDataset, DatasetKind};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::path::Path::new("out/example-dataset");
    let written = generate(DatasetKind::DenseYcb2d, 8, 2024, 256, 2, out, &|_| {})?;
    let read = CocoDataset::load(out.join("annotations.json"))?;
    assert_eq!(written, read);
    assert_eq!(read.images.len(), 8);
    let per_image = read.annotations.len() as f32 / 8.0;
    println!("{} images, {:.1} annotated objects per image -> {}", read.images.len(), per_image, out.display());
    assert!(per_image >= 12.0, "dense scenes hold many objects");
    for im in &read.images {
        assert!(out.join(&im.file_name).exists());
    }
    Ok(())
}
