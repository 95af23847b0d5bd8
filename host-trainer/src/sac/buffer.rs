//! Ring replay buffer of transitions (s, a, r, s', terminal), stored as flat f32 arrays.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// A fixed-capacity FIFO replay buffer.
#[derive(Clone, Debug)]
pub struct ReplayBuffer {
    /// Capacity in transitions.
    pub capacity: usize,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// Observations `[capacity, obs_dim]`.
    pub obs: Vec<f32>,
    /// Actions `[capacity, act_dim]`.
    pub act: Vec<f32>,
    /// Rewards `[capacity]`.
    pub rew: Vec<f32>,
    /// Next observations `[capacity, obs_dim]`.
    pub next_obs: Vec<f32>,
    /// 1.0 where the episode truly terminated (no bootstrap); time-limit ends are 0.
    pub terminal: Vec<f32>,
    /// Transitions stored (≤ capacity).
    pub len: usize,
    /// Next write position.
    pub pos: usize,
}

/// A sampled minibatch, flat row-major.
#[derive(Clone, Debug, Default)]
pub struct Batch {
    /// Rows.
    pub n: usize,
    /// Observations.
    pub obs: Vec<f32>,
    /// Actions.
    pub act: Vec<f32>,
    /// Rewards.
    pub rew: Vec<f32>,
    /// Next observations.
    pub next_obs: Vec<f32>,
    /// Terminal flags.
    pub terminal: Vec<f32>,
    /// 1.0 for rows from the demonstration buffer.
    pub demo: Vec<f32>,
}

impl ReplayBuffer {
    /// An empty buffer (memory is allocated as transitions arrive).
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        ReplayBuffer {
            capacity: capacity.max(1),
            obs_dim,
            act_dim,
            obs: Vec::new(),
            act: Vec::new(),
            rew: Vec::new(),
            next_obs: Vec::new(),
            terminal: Vec::new(),
            len: 0,
            pos: 0,
        }
    }

    /// Appends one transition, overwriting the oldest when full.
    pub fn push(&mut self, obs: &[f32], act: &[f32], rew: f32, next_obs: &[f32], terminal: bool) {
        debug_assert_eq!(obs.len(), self.obs_dim);
        debug_assert_eq!(act.len(), self.act_dim);
        let (od, ad) = (self.obs_dim, self.act_dim);
        let t = if terminal { 1.0 } else { 0.0 };
        if self.len < self.capacity && self.pos == self.len {
            self.obs.extend_from_slice(obs);
            self.act.extend_from_slice(act);
            self.rew.push(rew);
            self.next_obs.extend_from_slice(next_obs);
            self.terminal.push(t);
            self.len += 1;
        } else {
            let p = self.pos;
            self.obs[p * od..(p + 1) * od].copy_from_slice(obs);
            self.act[p * ad..(p + 1) * ad].copy_from_slice(act);
            self.rew[p] = rew;
            self.next_obs[p * od..(p + 1) * od].copy_from_slice(next_obs);
            self.terminal[p] = t;
        }
        self.pos = (self.pos + 1) % self.capacity;
    }

    /// Appends `n` uniformly drawn transitions to `batch`, flagged `demo`.
    pub fn sample_into(&self, n: usize, rng: &mut ChaCha8Rng, demo: bool, batch: &mut Batch) {
        if self.len == 0 {
            return;
        }
        let (od, ad) = (self.obs_dim, self.act_dim);
        for _ in 0..n {
            let i = rng.random_range(0..self.len);
            batch.obs.extend_from_slice(&self.obs[i * od..(i + 1) * od]);
            batch.act.extend_from_slice(&self.act[i * ad..(i + 1) * ad]);
            batch.rew.push(self.rew[i]);
            batch
                .next_obs
                .extend_from_slice(&self.next_obs[i * od..(i + 1) * od]);
            batch.terminal.push(self.terminal[i]);
            batch.demo.push(if demo { 1.0 } else { 0.0 });
            batch.n += 1;
        }
    }
}
