//! `short_candle_spin`: candle's element-wise workers get a short spin limit unless the
//! user chose one. A test binary of its own, because it writes the process environment.
const VAR: &str = "CANDLE_BARRIER_POOL_SPIN_LIMIT";

#[test]
fn sets_the_short_limit_unless_the_user_chose_one_and_the_ops_give_the_same_values() {
    use candle_core::{Device, Tensor};
    // written before any other thread reads the environment: this is the binary's only test
    std::env::remove_var(VAR);
    assert_eq!(odip_agent::short_candle_spin(), odip_agent::CANDLE_SPIN_LIMIT);
    assert_eq!(std::env::var(VAR).as_deref(), Ok(odip_agent::CANDLE_SPIN_LIMIT));
    std::env::set_var(VAR, "7000");
    assert_eq!(odip_agent::short_candle_spin(), "7000", "the user's limit is reported");
    assert_eq!(std::env::var(VAR).as_deref(), Ok("7000"), "and left as it was");
    // a large element-wise op (one that candle splits over its pool) still gives exact values
    let n = 1 << 20;
    let x = Tensor::arange(0f32, n as f32, &Device::Cpu).unwrap();
    let y: Vec<f32> = ((&x * 2.0).unwrap() + 1.0).unwrap().to_vec1().unwrap();
    assert!(y.iter().enumerate().all(|(i, &v)| v == 2.0 * i as f32 + 1.0));
}
