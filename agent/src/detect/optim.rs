//! AdamW whose state can be saved and restored, so that a long training can stop
//! and resume with bit-identical results.
//!
//! The update is candle-nn 0.11's `AdamW` operation for operation (the same
//! tensor expressions in the same order, so the same bits); candle's keeps its
//! moments private, which rules out a resume.
use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};

use crate::error::{AgentError, Result};

/// AdamW's hyper-parameters (candle's `ParamsAdamW` defaults: betas 0.9 / 0.999, eps 1e-8).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamWParams {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
}

impl Default for AdamWParams {
    fn default() -> Self {
        AdamWParams { lr: 0.001, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.01 }
    }
}

/// AdamW over a list of variables.
pub struct AdamW {
    vars: Vec<(Var, Var, Var)>,
    params: AdamWParams,
    step_t: usize,
}

/// What an [`AdamW`] has accumulated: the step count and both moments of every variable.
#[derive(Clone, Debug)]
pub struct AdamWState {
    pub step_t: usize,
    pub first: Vec<Tensor>,
    pub second: Vec<Tensor>,
}

impl AdamW {
    pub fn new(vars: Vec<Var>, params: AdamWParams) -> Result<Self> {
        let vars = vars
            .into_iter()
            .filter(|v| v.dtype().is_float())
            .map(|v| {
                let m = Var::zeros(v.shape(), v.dtype(), v.device())?;
                let s = Var::zeros(v.shape(), v.dtype(), v.device())?;
                Ok((v, m, s))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(AdamW { vars, params, step_t: 0 })
    }

    pub fn set_learning_rate(&mut self, lr: f64) {
        self.params.lr = lr;
    }

    /// One update from `grads`; variables without a gradient are left alone.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step_t += 1;
        let p = self.params;
        let lr_lambda = p.lr * p.weight_decay;
        let scale_m = 1f64 / (1f64 - p.beta1.powi(self.step_t as i32));
        let scale_v = 1f64 / (1f64 - p.beta2.powi(self.step_t as i32));
        for (theta, m, v) in &self.vars {
            if let Some(g) = grads.get(theta) {
                let next_m = ((m.as_tensor() * p.beta1)? + (g * (1.0 - p.beta1))?)?;
                let next_v = ((v.as_tensor() * p.beta2)? + (g.sqr()? * (1.0 - p.beta2))?)?;
                let m_hat = (&next_m * scale_m)?;
                let v_hat = (&next_v * scale_v)?;
                let next_theta = (theta.as_tensor() * (1f64 - lr_lambda))?;
                let adjusted = (m_hat / (v_hat.sqrt()? + p.eps)?)?;
                let next_theta = (next_theta - (adjusted * p.lr)?)?;
                m.set(&next_m)?;
                v.set(&next_v)?;
                theta.set(&next_theta)?;
            }
        }
        Ok(())
    }

    /// A copy of the accumulated state.
    pub fn state(&self) -> Result<AdamWState> {
        let copy = |t: &Var| t.as_tensor().copy();
        Ok(AdamWState {
            step_t: self.step_t,
            first: self.vars.iter().map(|(_, m, _)| copy(m)).collect::<candle_core::Result<_>>()?,
            second: self.vars.iter().map(|(_, _, v)| copy(v)).collect::<candle_core::Result<_>>()?,
        })
    }

    /// Restores a state taken from an optimiser over the same variables.
    pub fn restore(&mut self, s: &AdamWState) -> Result<()> {
        if s.first.len() != self.vars.len() || s.second.len() != self.vars.len() {
            return Err(AgentError::Data(format!("optimiser state holds {} moments, this optimiser has {} variables", s.first.len(), self.vars.len())));
        }
        for (k, ((theta, m, v), (a, b))) in self.vars.iter().zip(s.first.iter().zip(&s.second)).enumerate() {
            if a.dims() != theta.dims() || b.dims() != theta.dims() {
                return Err(AgentError::Data(format!("optimiser state: moment {k} has shape {:?}, its variable {:?}", a.dims(), theta.dims())));
            }
            m.set(a)?;
            v.set(b)?;
        }
        self.step_t = s.step_t;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Tensor};
    use candle_nn::Optimizer;

    /// The same bits as candle-nn's AdamW over a few steps of a small quadratic.
    #[test]
    fn matches_candle_adamw_bit_for_bit_and_restores() {
        let dev = Device::Cpu;
        let init = Tensor::new(&[[0.3f32, -1.2, 2.0], [0.7, 0.1, -0.4]], &dev).unwrap();
        let target = Tensor::new(&[[1.0f32, 0.5, -0.5], [0.0, 2.0, 1.0]], &dev).unwrap();
        let loss = |w: &Var| (w.as_tensor() - &target).unwrap().sqr().unwrap().sum_all().unwrap();
        let (a, b) = (Var::from_tensor(&init).unwrap(), Var::from_tensor(&init).unwrap());
        let params = AdamWParams { lr: 0.05, weight_decay: 1e-4, ..Default::default() };
        let mut ours = AdamW::new(vec![a.clone()], params).unwrap();
        let cp = candle_nn::ParamsAdamW { lr: 0.05, weight_decay: 1e-4, ..Default::default() };
        let mut theirs = candle_nn::AdamW::new(vec![b.clone()], cp).unwrap();
        for step in 0..7 {
            let lr = 0.05 * (1.0 + step as f64) / 7.0;
            ours.set_learning_rate(lr);
            theirs.set_learning_rate(lr);
            ours.step(&loss(&a).backward().unwrap()).unwrap();
            theirs.step(&loss(&b).backward().unwrap()).unwrap();
        }
        let bits = |v: &Var| v.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap().iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a), bits(&b));
        // stop after 4 steps, restore into a fresh optimiser, go on: the same as 7 straight
        let c = Var::from_tensor(&init).unwrap();
        let mut first = AdamW::new(vec![c.clone()], params).unwrap();
        for step in 0..4 {
            first.set_learning_rate(0.05 * (1.0 + step as f64) / 7.0);
            first.step(&loss(&c).backward().unwrap()).unwrap();
        }
        let saved = first.state().unwrap();
        let mut second = AdamW::new(vec![c.clone()], params).unwrap();
        second.restore(&saved).unwrap();
        for step in 4..7 {
            second.set_learning_rate(0.05 * (1.0 + step as f64) / 7.0);
            second.step(&loss(&c).backward().unwrap()).unwrap();
        }
        assert_eq!(bits(&c), bits(&a));
        let wrong = AdamWState { step_t: 1, first: vec![], second: vec![] };
        assert!(second.restore(&wrong).unwrap_err().to_string().contains("0 moments"));
    }
}
