pub mod bench;
pub mod dataset;
pub mod demo;
pub mod detector;
pub mod grasp;
pub mod names;
pub mod run;
pub mod sheet;
