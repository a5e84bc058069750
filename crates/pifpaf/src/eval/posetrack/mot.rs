//! CLEAR-MOT event accounting (Bernardin and Stiefelhagen, EURASIP JIVP 2008) as
//! py-motmetrics' `MOTAccumulator.update` (1.2 to 1.4, with `max_switch_time = inf`) does it
//! for poseval, one accumulator per joint and sequence.

use std::collections::{HashMap, HashSet};

use serde::Serialize;

use crate::{Error, Result};

/// The event counts of one joint, motmetrics' `num_objects`, `num_misses`,
/// `num_false_positives`, `num_matches`, `num_switches`, and the distance sum poseval takes
/// for MOTP.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct JointCounts {
    /// Ground-truth joints, matched or not.
    pub objects: u64,
    /// Ground-truth joints left unmatched.
    pub misses: u64,
    /// Predicted joints left unmatched.
    pub false_positives: u64,
    /// Matches that keep (or start) an object's pairing.
    pub matches: u64,
    /// Matches that pair an object with another hypothesis than its last one.
    pub switches: u64,
    /// poseval's `accAll[i].events['D'].sum()`: the distances of all of motmetrics' events,
    /// including its `RAW` events (every pair within the threshold) and the `ASCEND`,
    /// `TRANSFER` and `MIGRATE` events besides each match's own. So poseval's MOTP counts
    /// far more than the matched distances.
    pub distance_sum: f64,
}

impl JointCounts {
    /// motmetrics' `num_detections`: matches and switches.
    pub fn detections(&self) -> u64 {
        self.matches + self.switches
    }

    /// Adds another sequence's counts, as poseval's `metricsMidAll[...] += ...`.
    pub fn add(&mut self, other: &Self) {
        self.objects += other.objects;
        self.misses += other.misses;
        self.false_positives += other.false_positives;
        self.matches += other.matches;
        self.switches += other.switches;
        self.distance_sum += other.distance_sum;
    }
}

/// The state of one motmetrics accumulator: who was paired with whom.
#[derive(Debug, Default)]
pub(super) struct Accumulator {
    counts: JointCounts,
    /// motmetrics' `m`: each object's last hypothesis.
    last_hypothesis: HashMap<i64, i64>,
    /// motmetrics' `res_m`: each hypothesis' last object, set by the assignment step only.
    last_object: HashMap<i64, i64>,
    /// The keys of motmetrics' `last_match`.
    matched_objects: HashSet<i64>,
    /// The keys of motmetrics' `hypHistory`.
    matched_hypotheses: HashSet<i64>,
    /// The `D` column of the events table, NaN as 0 in place, so that its sum is numpy's.
    distances: Vec<f64>,
}

impl Accumulator {
    /// One frame: `distances[i * hypotheses.len() + j]` between object `i` and hypothesis
    /// `j`, NaN where they may not pair. As motmetrics: first every object whose last
    /// hypothesis is here, at a finite distance, keeps it (in object order); then the rest
    /// are assigned by minimum total distance among the pairings of most pairs (scipy's
    /// `linear_sum_assignment` on motmetrics' "expensive edges" matrix, solved with the
    /// `lsap` crate, a port of scipy's solver that breaks ties as it does), a pair whose
    /// object had another hypothesis counting as a switch; what is left is missed or false.
    pub(super) fn update(&mut self, objects: &[i64], hypotheses: &[i64], distances: &[f64]) -> Result<()> {
        let (n, m) = (objects.len(), hypotheses.len());
        if distances.len() != n * m {
            return Err(Error::invalid("distances", format!("{} for {n} x {m} pairs", distances.len())));
        }
        // RAW events: one for the frame, one per finite pair, one per unpaired id
        self.distances.push(0.0);
        self.distances.extend(distances.iter().filter(|d| d.is_finite()));
        let unpaired_objects = (0..n).filter(|&i| (0..m).all(|j| !distances[i * m + j].is_finite())).count();
        let unpaired_hypotheses = (0..m).filter(|&j| (0..n).all(|i| !distances[i * m + j].is_finite())).count();
        self.distances.extend(std::iter::repeat_n(0.0, unpaired_objects + unpaired_hypotheses));

        let mut object_done = vec![false; n];
        let mut hypothesis_done = vec![false; m];
        if n > 0 && m > 0 {
            for (i, object) in objects.iter().enumerate() {
                let Some(&previous) = self.last_hypothesis.get(object) else { continue };
                let Some(j) = (0..m).find(|&j| !hypothesis_done[j] && hypotheses[j] == previous) else { continue };
                let d = distances[i * m + j];
                if d.is_finite() {
                    object_done[i] = true;
                    hypothesis_done[j] = true;
                    self.matched_objects.insert(*object);
                    self.matched_hypotheses.insert(previous);
                    self.counts.matches += 1;
                    self.distances.push(d);
                }
            }

            let masked: Vec<f64> = (0..n * m)
                .map(|k| if object_done[k / m] || hypothesis_done[k % m] { f64::NAN } else { distances[k] })
                .collect();
            let (rows, cols) = lsap::solve(n, m, &expensive_edges(&masked, n.min(m)), false)
                .map_err(|e| Error::invalid("assignment", format!("{e:?}")))?;
            for (i, j) in rows.into_iter().zip(cols) {
                let d = masked[i * m + j];
                if !d.is_finite() {
                    continue;
                }
                let (object, hypothesis) = (objects[i], hypotheses[j]);
                let switch = self.last_hypothesis.get(&object).is_some_and(|&h| h != hypothesis);
                if switch && !self.matched_hypotheses.contains(&hypothesis) {
                    self.distances.push(d); // ASCEND
                }
                if self.last_object.get(&hypothesis).is_some_and(|&o| o != object) {
                    if !self.matched_objects.contains(&object) {
                        self.distances.push(d); // MIGRATE
                    }
                    self.distances.push(d); // TRANSFER
                }
                self.matched_hypotheses.insert(hypothesis);
                self.matched_objects.insert(object);
                if switch {
                    self.counts.switches += 1;
                } else {
                    self.counts.matches += 1;
                }
                self.distances.push(d);
                object_done[i] = true;
                hypothesis_done[j] = true;
                self.last_hypothesis.insert(object, hypothesis);
                self.last_object.insert(hypothesis, object);
            }
        }
        let misses = object_done.iter().filter(|&&done| !done).count();
        let false_positives = hypothesis_done.iter().filter(|&&done| !done).count();
        self.distances.extend(std::iter::repeat_n(0.0, misses + false_positives));
        self.counts.objects += n as u64;
        self.counts.misses += misses as u64;
        self.counts.false_positives += false_positives as u64;
        Ok(())
    }

    /// The counts so far, with the distances summed as pandas' `events['D'].sum()`.
    pub(super) fn counts(&self) -> JointCounts {
        JointCounts { distance_sum: crate::numpy::sum(&self.distances), ..self.counts }
    }
}

/// motmetrics' `add_expensive_edges`: pairs that may not pair cost `2 r c + 1` (`r` the
/// smaller side, `c` one more than the largest absolute finite cost), so that a pairing of
/// more finite pairs always costs less; all zeros when no pair is finite.
fn expensive_edges(costs: &[f64], r: usize) -> Vec<f64> {
    let largest = costs.iter().filter(|c| c.is_finite()).map(|c| c.abs()).reduce(f64::max);
    let Some(largest) = largest else { return vec![0.0; costs.len()] };
    let expensive = (2 * r) as f64 * (largest + 1.0) + 1.0;
    costs.iter().map(|&c| if c.is_finite() { c } else { expensive }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const NAN: f64 = f64::NAN;

    #[test]
    fn a_kept_pairing_beats_a_closer_hypothesis() {
        let mut acc = Accumulator::default();
        acc.update(&[1], &[10], &[0.3]).unwrap();
        // hypothesis 11 is closer, but object 1 keeps 10
        acc.update(&[1], &[10, 11], &[0.4, 0.1]).unwrap();
        let c = acc.counts();
        assert_eq!((c.objects, c.matches, c.switches, c.misses, c.false_positives), (2, 2, 0, 0, 1));
        // RAW 0.3, MATCH 0.3; RAW 0.4 + 0.1, MATCH 0.4
        assert!((c.distance_sum - 1.5).abs() < 1e-12, "{}", c.distance_sum);
    }

    #[test]
    fn most_pairs_first_then_least_distance() {
        let mut acc = Accumulator::default();
        // pairing the closest (1, 10) would leave object 2 alone: (1, 11) and (2, 10) instead
        acc.update(&[1, 2], &[10, 11], &[0.1, 0.2, 0.15, NAN]).unwrap();
        let c = acc.counts();
        assert_eq!((c.matches, c.misses, c.false_positives), (2, 0, 0));
        // motmetrics: 0.8000000000000002
        assert_eq!(c.distance_sum, 0.1 + 0.2 + 0.15 + 0.2 + 0.15);
    }

    #[test]
    fn a_switch_and_its_extra_events() {
        let mut acc = Accumulator::default();
        acc.update(&[1, 2], &[10, 11], &[0.1, NAN, NAN, 0.2]).unwrap();
        // object 1 now only near 11: a switch (11 was matched before, no ASCEND), and 11
        // last belonged to object 2 (TRANSFER; object 1 was matched before, no MIGRATE)
        acc.update(&[1, 2], &[10, 11], &[NAN, 0.3, NAN, NAN]).unwrap();
        let c = acc.counts();
        assert_eq!((c.objects, c.matches, c.switches, c.misses, c.false_positives), (4, 2, 1, 1, 1));
        let want = (0.1 + 0.2) * 2.0 + 0.3 * 3.0;
        assert!((c.distance_sum - want).abs() < 1e-12, "{}", c.distance_sum);
    }

    #[test]
    fn nothing_to_pair() {
        let mut acc = Accumulator::default();
        acc.update(&[0], &[0], &[NAN]).unwrap();
        acc.update(&[], &[5], &[]).unwrap();
        let c = acc.counts();
        assert_eq!((c.objects, c.misses, c.false_positives, c.detections()), (1, 1, 2, 0));
        assert_eq!(c.distance_sum, 0.0);
        assert!(acc.update(&[1], &[2, 3], &[0.1]).is_err());
    }
}
