//! LeRobot's observation and action queues (`populate_queues`, `select_action`), as index
//! bookkeeping over storage that lives in the arena.
//!
//! - Observation queue, capacity n_obs_steps: a queue that is not full is filled with copies of
//!   the current observation (so after `reset()` the first observation fills every slot);
//!   otherwise the newest replaces the oldest. Runs on every step.
//! - Action queue, capacity n_action_steps: filled with one chunk's slice when empty, popped
//!   front first.
#![forbid(unsafe_code)]

use crate::config::MAX_OBS_STEPS;

/// Ring of observation slots. Physical slot `i` holds one frame, one state and (when
/// `encoded[i]` matches its frame id) that frame's features.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ObsQueue {
    cap: usize,
    len: usize,
    /// Physical index of the oldest slot.
    head: usize,
    /// Frame id held by each physical slot.
    frame_id: [u32; MAX_OBS_STEPS],
    /// Frame id whose features each physical slot's feature cache holds.
    encoded: [Option<u32>; MAX_OBS_STEPS],
}

/// Where `push` wants the new observation written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PushPlan {
    /// Physical slots that must receive a copy of the observation (1 when full, more while filling).
    pub first: usize,
    /// Number of consecutive (ring order) slots starting at `first`.
    pub count: usize,
}

impl ObsQueue {
    /// An empty queue of `cap` (1..=MAX_OBS_STEPS) slots.
    pub const fn new(cap: usize) -> Self {
        ObsQueue {
            cap,
            len: 0,
            head: 0,
            frame_id: [0; MAX_OBS_STEPS],
            encoded: [None; MAX_OBS_STEPS],
        }
    }
    /// Empties the queue.
    pub fn clear(&mut self) {
        *self = Self::new(self.cap);
    }
    /// Capacity.
    pub fn capacity(&self) -> usize {
        self.cap
    }
    /// Whether the queue holds `cap` observations.
    pub fn is_full(&self) -> bool {
        self.len == self.cap
    }
    /// Records a new observation with frame id `id`; returns which physical slots to write.
    pub fn push(&mut self, id: u32) -> PushPlan {
        if self.len < self.cap {
            let first = (self.head + self.len) % self.cap;
            let count = self.cap - self.len;
            for j in 0..count {
                let p = (first + j) % self.cap;
                self.frame_id[p] = id;
                self.encoded[p] = None;
            }
            self.len = self.cap;
            PushPlan { first, count }
        } else {
            let p = self.head;
            self.head = (self.head + 1) % self.cap;
            self.frame_id[p] = id;
            self.encoded[p] = None;
            PushPlan { first: p, count: 1 }
        }
    }
    /// Physical slot of the `i`-th oldest observation.
    pub fn slot(&self, i: usize) -> usize {
        (self.head + i) % self.cap
    }
    /// Frame id in physical slot `p`.
    pub fn frame_id(&self, p: usize) -> u32 {
        self.frame_id[p]
    }
    /// Whether slot `p`'s feature cache is current.
    pub fn is_encoded(&self, p: usize) -> bool {
        self.encoded[p] == Some(self.frame_id[p])
    }
    /// Forgets every cached feature (the next chunk re-encodes every queued frame).
    pub fn invalidate_features(&mut self) {
        self.encoded = [None; MAX_OBS_STEPS];
    }
    /// Marks slot `p`'s features as computed for its frame.
    pub fn set_encoded(&mut self, p: usize) {
        self.encoded[p] = Some(self.frame_id[p]);
    }
}

/// FIFO of action indices over `cap` slots in the arena.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ActionQueue {
    cap: usize,
    len: usize,
    head: usize,
}

impl ActionQueue {
    /// An empty queue of `cap` slots.
    pub const fn new(cap: usize) -> Self {
        ActionQueue {
            cap,
            len: 0,
            head: 0,
        }
    }
    /// Empties the queue.
    pub fn clear(&mut self) {
        self.len = 0;
        self.head = 0;
    }
    /// Queued actions.
    pub fn len(&self) -> usize {
        self.len
    }
    /// Whether no action is queued.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Marks the queue as holding `cap` actions in slots 0..cap (after a chunk was written there).
    pub fn fill(&mut self) {
        self.head = 0;
        self.len = self.cap;
    }
    /// Marks the queue as holding `n` ≤ `cap` actions in slots 0..n (after a merged chunk was
    /// written there).
    pub fn fill_n(&mut self, n: usize) {
        self.head = 0;
        self.len = n.min(self.cap);
    }
    /// Slot of the `i`-th queued action (0 = front), `i` < len.
    pub fn slot(&self, i: usize) -> usize {
        (self.head + i) % self.cap
    }
    /// Slot of the front action, removed from the queue; `None` when empty.
    pub fn pop(&mut self) -> Option<usize> {
        if self.len == 0 {
            return None;
        }
        let s = self.head;
        self.head = (self.head + 1) % self.cap;
        self.len -= 1;
        Some(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn first_observation_fills_every_slot() {
        let mut q = ObsQueue::new(3);
        assert_eq!(q.push(7), PushPlan { first: 0, count: 3 });
        assert!((0..3).all(|i| q.frame_id(q.slot(i)) == 7));
        assert_eq!(q.push(8), PushPlan { first: 0, count: 1 });
        let order: [u32; 3] = core::array::from_fn(|i| q.frame_id(q.slot(i)));
        assert_eq!(order, [7, 7, 8]);
        q.push(9);
        let order: [u32; 3] = core::array::from_fn(|i| q.frame_id(q.slot(i)));
        assert_eq!(order, [7, 8, 9]);
        q.push(10);
        let order: [u32; 3] = core::array::from_fn(|i| q.frame_id(q.slot(i)));
        assert_eq!(order, [8, 9, 10]);
    }
    #[test]
    fn encoded_tracks_frames() {
        let mut q = ObsQueue::new(2);
        q.push(1);
        let p = q.slot(1);
        assert!(!q.is_encoded(p));
        q.set_encoded(p);
        assert!(q.is_encoded(p));
        q.push(2);
        assert!(!q.is_encoded(q.slot(1)));
        assert!(q.is_encoded(q.slot(0)));
    }
    #[test]
    fn action_fifo() {
        let mut a = ActionQueue::new(3);
        assert_eq!(a.pop(), None);
        a.fill();
        assert_eq!(
            [a.pop(), a.pop(), a.pop(), a.pop()],
            [Some(0), Some(1), Some(2), None]
        );
    }
}
