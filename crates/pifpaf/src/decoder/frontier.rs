//! Growing a pose from its seed along the skeleton, best connection first (paper Sec. IV-A
//! "Greedy Decoder with Frontier"; openpifpaf `CifCaf::_grow`).

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use super::caf_scored::CafScored;
use super::connection::{self, ConnectionMethod, Joint};
use crate::metadata::Connection;

/// One frontier entry: a connection `start -> end` to try, with the best score it can reach
/// and, once computed, its target joint.
#[derive(Debug, Clone, Copy)]
struct Entry {
    max_score: f32,
    joint: Option<Joint>,
    start: usize,
    end: usize,
}

impl PartialEq for Entry {
    fn eq(&self, other: &Self) -> bool {
        self.max_score == other.max_score
    }
}
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        self.max_score.total_cmp(&other.max_score)
    }
}

/// Thresholds and switches of a growth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GrowConfig {
    /// A new keypoint needs at least this score (`--keypoint-threshold`).
    pub keypoint_threshold: f64,
    /// ... and at least this share of its source's score (`--keypoint-threshold-rel`).
    pub keypoint_threshold_rel: f64,
    /// Take each connection as soon as it is computed instead of re-queueing it by its score
    /// (`--greedy`).
    pub greedy: bool,
    /// Check that the backward association leads back to the source (`--no-reverse-match`
    /// turns it off; openpifpaf 0.13.11 accepts that flag but never passes it to its C++
    /// decoder).
    pub reverse_match: bool,
    /// How associations become a keypoint (`--connection-method`).
    pub connection_method: ConnectionMethod,
    /// Association search radius in units of half the source scale.
    pub filter_sigmas: f64,
}

/// The skeleton and the frontier's working memory; one per decode, reused across poses.
pub struct Grower<'a> {
    skeleton: &'a [Connection],
    n_keypoints: usize,
    heap: BinaryHeap<Entry>,
    in_frontier: Vec<bool>,
}

impl<'a> Grower<'a> {
    /// A grower over `skeleton` for poses of `n_keypoints`.
    pub fn new(skeleton: &'a [Connection], n_keypoints: usize) -> Self {
        Self { skeleton, n_keypoints, heap: BinaryHeap::new(), in_frontier: vec![false; n_keypoints * n_keypoints] }
    }

    fn reset(&mut self, joints: &[Joint]) {
        self.heap.clear();
        self.in_frontier.fill(false);
        for j in 0..self.n_keypoints {
            if joints[j].v != 0.0 {
                self.add_from(joints, j);
            }
        }
    }

    /// Queues every connection from `start` to a keypoint not yet found.
    fn add_from(&mut self, joints: &[Joint], start: usize) {
        let max_score = joints[start].v.sqrt() as f32;
        for &(a, b) in self.skeleton {
            let end = match start {
                s if s == a => b,
                s if s == b => a,
                _ => continue,
            };
            let key = start * self.n_keypoints + end;
            if joints[end].v > 0.0 || self.in_frontier[key] {
                continue;
            }
            self.heap.push(Entry { max_score, joint: None, start, end });
            self.in_frontier[key] = true;
        }
    }

    /// Completes `joints` from the keypoints it has, connecting through `caf`.
    /// `reverse_limit`: sources of this index or above are not reverse-matched (they lie
    /// outside the occupancy map).
    pub fn grow(&mut self, joints: &mut [Joint], caf: &CafScored, config: &GrowConfig, reverse_limit: usize) {
        self.reset(joints);
        while let Some(entry) = self.heap.pop() {
            if joints[entry.end].v > 0.0 {
                continue;
            }
            let joint = match entry.joint {
                Some(joint) => joint,
                None => {
                    let joint = self.connection_value(joints, caf, entry.start, entry.end, config, reverse_limit);
                    if joint.v == 0.0 {
                        continue;
                    }
                    if !config.greedy {
                        self.heap.push(Entry { max_score: joint.v as f32, joint: Some(joint), ..entry });
                        continue;
                    }
                    joint
                }
            };
            joints[entry.end] = joint;
            self.add_from(joints, entry.end);
        }
    }

    /// The keypoint `end` reached from `start`, or a zero joint below the thresholds or when
    /// the reverse match fails (openpifpaf `_connection_value`).
    fn connection_value(
        &self,
        joints: &[Joint],
        caf: &CafScored,
        start: usize,
        end: usize,
        config: &GrowConfig,
        reverse_limit: usize,
    ) -> Joint {
        let Some((k, forward)) = self.skeleton.iter().enumerate().find_map(|(k, &(a, b))| match (a, b) {
            _ if (a, b) == (start, end) => Some((k, true)),
            _ if (b, a) == (start, end) => Some((k, false)),
            _ => None,
        }) else {
            return Joint::default();
        };
        let (ahead, back) =
            if forward { (&caf.forward[k], &caf.backward[k]) } else { (&caf.backward[k], &caf.forward[k]) };
        let source = joints[start];
        let method = config.connection_method;
        let mut new = connection::grow(ahead, source.x, source.y, source.s, config.filter_sigmas, method);
        if new.v == 0.0 {
            return new;
        }
        new.v = (new.v * source.v).sqrt(); // geometric mean
        if new.v < config.keypoint_threshold || new.v < source.v * config.keypoint_threshold_rel {
            return Joint::default();
        }
        if config.reverse_match && start < reverse_limit {
            let reverse = connection::grow(back, new.x, new.y, new.s, config.filter_sigmas, method);
            if reverse.v == 0.0 || (source.x - reverse.x).abs() + (source.y - reverse.y).abs() > source.s {
                return Joint::default();
            }
        }
        new
    }

    /// Fills every keypoint still missing with a copy of its neighbour at score 1e-5
    /// (openpifpaf `_flood_fill`, the last step of force-complete).
    pub fn flood_fill(&mut self, joints: &mut [Joint]) {
        self.reset(joints);
        while let Some(entry) = self.heap.pop() {
            if joints[entry.end].v > 0.0 {
                continue;
            }
            joints[entry.end] = Joint { v: 0.00001, ..joints[entry.start] };
            self.add_from(joints, entry.end);
        }
    }
}
