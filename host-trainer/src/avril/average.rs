//! A Polyak average of AVRIL's weights (`[avril.train] weight_average`): an exponential moving
//! average w̄ ← d·w̄ + (1 − d)·w of every variable, updated after each optimizer step and
//! started at the initial weights.
//!
//! Why: a fit's selection criterion moves with its seed by more than candidates differ
//! (rule 10 in docs/detection.md), and the last steps of a noisy Adam run land anywhere in a basin;
//! their average is a flatter, less seed-dependent reward. Training itself continues from the
//! raw weights; [`WeightAverage::swap`] puts the average in for validation and back out.

use candle_core::{Result, Tensor};

use super::AvrilModel;

/// The running average of a model's variables, in [`AvrilModel::vars`] order.
pub struct WeightAverage {
    decay: f32,
    average: Vec<Vec<f32>>,
}

/// A variable's values in logical (row-major) order.
fn values(t: &Tensor) -> Result<Vec<f32>> {
    t.flatten_all()?.to_vec1()
}

impl WeightAverage {
    /// The average of `model`'s current weights with decay `decay` ∈ (0, 1).
    pub fn new(model: &AvrilModel, decay: f64) -> Result<Self> {
        let average = (model.vars().iter())
            .map(|v| values(v.as_tensor()))
            .collect::<Result<_>>()?;
        Ok(Self {
            decay: decay as f32,
            average,
        })
    }

    /// Folds the model's current weights into the average.
    pub fn update(&mut self, model: &AvrilModel) -> Result<()> {
        let (d, e) = (self.decay, 1.0 - self.decay);
        for (var, avg) in model.vars().iter().zip(&mut self.average) {
            for (a, w) in avg.iter_mut().zip(values(var.as_tensor())?) {
                *a = d * *a + e * w;
            }
        }
        Ok(())
    }

    /// Exchanges the model's weights with the average: once puts the average in, twice gives
    /// back the weights as they were.
    pub fn swap(&mut self, model: &AvrilModel) -> Result<()> {
        for (var, avg) in model.vars().iter().zip(&mut self.average) {
            let t = var.as_tensor();
            let current = values(t)?;
            var.set(&Tensor::from_slice(avg, t.shape(), t.device())?)?;
            *avg = current;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::avril::{AvrilConfig, Normaliser};

    fn model() -> AvrilModel {
        let cfg = AvrilConfig {
            hidden: vec![4],
            ..AvrilConfig::door()
        };
        let dim = cfg.state.dim();
        let norm = Normaliser::fit((0..8).map(|i| vec![i as f32; dim]));
        AvrilModel::new(&cfg, norm).unwrap()
    }

    fn flat(m: &AvrilModel) -> Vec<f32> {
        m.vars()
            .iter()
            .flat_map(|v| values(v.as_tensor()).unwrap())
            .collect()
    }

    fn set_all(m: &AvrilModel, x: f32) {
        for v in m.vars() {
            let t = v.as_tensor();
            v.set(&Tensor::full(x, t.shape(), t.device()).unwrap())
                .unwrap();
        }
    }

    #[test]
    fn the_average_follows_the_weights_at_its_decay_and_swaps_back() {
        let m = model();
        set_all(&m, 1.0);
        let mut avg = WeightAverage::new(&m, 0.75).unwrap();
        set_all(&m, 5.0);
        avg.update(&m).unwrap(); // 0.75·1 + 0.25·5 = 2
        set_all(&m, 6.0);
        avg.update(&m).unwrap(); // 0.75·2 + 0.25·6 = 3
        avg.swap(&m).unwrap();
        assert!(flat(&m).iter().all(|&w| w == 3.0));
        avg.swap(&m).unwrap();
        assert!(flat(&m).iter().all(|&w| w == 6.0));
    }
}
