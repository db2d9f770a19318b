//! The GA baseline (paper, section 4.3), with MATLAB `ga` semantics for bit strings:
//! individuals are the actuator bits of the changeable modules; fitness F = D + W C with
//! C from the same grid checker; rank fitness scaling, stochastic uniform selection,
//! elite children copied unchanged, scattered crossover for `round(crossover_fraction *
//! (population - elite))` children and uniform bit mutation (rate 0.01) for the rest;
//! a stall limit ends a run whose best fitness stops improving.

use std::collections::HashMap;

use rand::seq::SliceRandom;
use rand::{Rng, RngCore};

use super::motion::{PlanContext, SubSubSolver};
pub use super::options::GaOptions;
use crate::kinematics::{Code, Module, actuator_bits};

/// The GA sub-sub-solver.
#[derive(Debug, Clone, Default)]
pub struct Ga {
    pub opts: GaOptions,
    /// Size of every generation of the last run (for tests).
    pub last_generation_sizes: Vec<usize>,
    /// Elites carried unchanged into each generation of the last run.
    pub last_elite_counts: Vec<usize>,
    /// Best fitness of each generation of the last run.
    pub last_best_fitness: Vec<f64>,
}

type Bits = Vec<bool>;

fn decode(current: &Code, changeable: &[usize], bits: &[bool]) -> Code {
    let mut code = current.clone();
    for (slot, &k) in changeable.iter().enumerate() {
        let b = &bits[3 * slot..3 * slot + 3];
        code.set_state(k, 4 * u8::from(b[0]) + 2 * u8::from(b[1]) + u8::from(b[2]));
    }
    code
}

/// Encode a code's changeable modules as bits (used by tests).
pub fn encode(code: &Code, changeable: &[usize]) -> Vec<bool> {
    changeable
        .iter()
        .flat_map(|&k| actuator_bits(code.state(k)))
        .collect()
}

/// MATLAB fitscalingrank: expectation proportional to 1/sqrt(rank), summing to `parents`.
fn rank_scaling(order: &[usize], parents: usize) -> Vec<f64> {
    let mut expectation = vec![0.0; order.len()];
    for (rank, &i) in order.iter().enumerate() {
        expectation[i] = 1.0 / ((rank + 1) as f64).sqrt();
    }
    let sum: f64 = expectation.iter().sum();
    expectation
        .iter()
        .map(|e| e * parents as f64 / sum)
        .collect()
}

/// MATLAB selectionstochunif: one random offset, equal steps along the expectations.
fn stochastic_uniform(expectation: &[f64], parents: usize, rng: &mut dyn RngCore) -> Vec<usize> {
    let total: f64 = expectation.iter().sum();
    let step = total / parents as f64;
    let mut pos = rng.random::<f64>() * step;
    let mut out = Vec::with_capacity(parents);
    let mut acc = 0.0;
    let mut i = 0;
    while out.len() < parents && i < expectation.len() {
        acc += expectation[i];
        while pos < acc && out.len() < parents {
            out.push(i);
            pos += step;
        }
        i += 1;
    }
    while out.len() < parents {
        out.push(expectation.len() - 1);
    }
    out
}

impl<M: Module> SubSubSolver<M> for Ga {
    fn solve(
        &mut self,
        ctx: &PlanContext<'_, M>,
        current: &Code,
        target: &M::Pose,
        changeable: &[usize],
        rng: &mut dyn RngCore,
    ) -> Option<Code> {
        let o = self.opts;
        let pop_size = o.population.max(2);
        let elite = o.elite.min(pop_size);
        let n_bits = 3 * changeable.len();
        let n_xover = (o.crossover_fraction * (pop_size - elite) as f64).round() as usize;
        let n_mut = pop_size - elite - n_xover;
        let w = ctx.opts.collision_weight;
        let mut cache: HashMap<Bits, (f64, bool)> = HashMap::new();
        let mut fitness = |bits: &Bits| -> (f64, bool) {
            if let Some(f) = cache.get(bits) {
                return *f;
            }
            let code = decode(current, changeable, bits);
            let col = ctx.check(current, &code).is_collision();
            let f = (
                ctx.distance(&code, target)
                    + if col { w } else { 0.0 }
                    + ctx.dynamics_cost(current, &code),
                col,
            );
            cache.insert(bits.clone(), f);
            f
        };
        let mut pop: Vec<Bits> = (0..pop_size)
            .map(|_| (0..n_bits).map(|_| rng.random::<bool>()).collect())
            .collect();
        self.last_generation_sizes.clear();
        self.last_elite_counts.clear();
        self.last_best_fitness.clear();
        let mut best: (f64, bool, Bits) = (f64::INFINITY, true, Vec::new());
        let mut stall = 0;
        for _ in 0..o.generations {
            self.last_generation_sizes.push(pop.len());
            let scores: Vec<(f64, bool)> = pop.iter().map(&mut fitness).collect();
            let mut order: Vec<usize> = (0..pop.len()).collect();
            order.sort_by(|&a, &b| scores[a].0.total_cmp(&scores[b].0));
            let top = order[0];
            self.last_best_fitness.push(scores[top].0);
            if scores[top].0 < best.0 - 1e-6 {
                stall = 0;
            } else {
                stall += 1;
            }
            if scores[top].0 < best.0 {
                best = (scores[top].0, scores[top].1, pop[top].clone());
            }
            if stall >= o.stall_generations {
                break;
            }
            let parents_needed = 2 * n_xover + n_mut;
            let expectation = rank_scaling(&order, parents_needed);
            let mut parents = stochastic_uniform(&expectation, parents_needed, rng);
            parents.shuffle(rng);
            let mut next: Vec<Bits> = order[..elite].iter().map(|&i| pop[i].clone()).collect();
            self.last_elite_counts.push(next.len());
            for c in 0..n_xover {
                let (a, b) = (&pop[parents[2 * c]], &pop[parents[2 * c + 1]]);
                next.push(
                    (0..n_bits)
                        .map(|k| if rng.random::<bool>() { a[k] } else { b[k] })
                        .collect(),
                );
            }
            for m in 0..n_mut {
                let p = &pop[parents[2 * n_xover + m]];
                next.push(
                    p.iter()
                        .map(|&bit| {
                            if rng.random::<f64>() < o.mutation_rate {
                                !bit
                            } else {
                                bit
                            }
                        })
                        .collect(),
                );
            }
            pop = next;
        }
        // The last generation is evaluated too.
        for bits in &pop {
            let (f, col) = fitness(bits);
            if f < best.0 {
                best = (f, col, bits.clone());
            }
        }
        if best.1 || best.2.is_empty() {
            return None;
        }
        Some(decode(current, changeable, &best.2))
    }
}
