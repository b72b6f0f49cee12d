//! Handing a new skill version to the running supervisor without ever making the loop wait.
//!
//! A thread that adapts the skill (re-registration, re-learning) builds the new version's
//! primitive — every allocation happens there — and [`SkillSlot::offer`]s it. The loop looks at
//! the slot only with `try_lock` ([`SkillSlot::try_swap`]): when the slot is busy it simply
//! looks again at a later tick. A swap moves the new primitive in and the old one out into the
//! slot's `retired` place, so nothing is freed inside the loop either; the adapting thread
//! collects the retired version ([`SkillSlot::take_retired`]) and drops it. A new offer is
//! taken only once the previous retired one has been collected.
//!
//! The adapting thread also reports each decision it takes ([`SkillSlot::report`]: an
//! [`Event::Adapted`], accepted or refused and why); the loop moves the waiting reports into the
//! tick's events with the same `try_lock` ([`SkillSlot::drain_reports`]), so every decision is in
//! the log. Reports wait in a fixed buffer; one that finds it full is counted, not queued.
//!
//! The supervisor swaps when no skill runs, or while one runs at a cycle boundary (the
//! executor's completed cycles cross an integer), and seeds the new primitive from the measured
//! state with the same transfer blend as any switch of controller (`blend.rs`).

use crate::executor::Primitive;
use crate::tick::{Event, Events, SkillMethod};
use std::sync::Mutex;

/// A skill version offered to the supervisor.
pub struct SkillOffer {
    /// Its version number (as written next to the log).
    pub version: u32,
    /// Its executor primitive, built outside the loop.
    pub primitive: Box<dyn Primitive + Send>,
    /// How it was made (recorded in the `SkillSwapped` event and the status).
    pub method: SkillMethod,
}

impl std::fmt::Debug for SkillOffer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SkillOffer")
            .field("version", &self.version)
            .finish_non_exhaustive()
    }
}

#[derive(Default)]
struct SlotState {
    incoming: Option<SkillOffer>,
    retired: Option<SkillOffer>,
    /// Decisions waiting to be logged (fixed capacity: no allocation in the loop).
    reports: Events,
}

/// The one-place mailbox between the adapting thread and the loop.
#[derive(Default)]
pub struct SkillSlot {
    state: Mutex<SlotState>,
}

impl std::fmt::Debug for SkillSlot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SkillSlot").finish_non_exhaustive()
    }
}

impl SkillSlot {
    /// An empty slot.
    pub fn new() -> Self {
        Self::default()
    }

    /// Offer `offer` for the next swap (outside the loop; may wait briefly for the loop's
    /// `try_lock`). An earlier offer not taken yet is replaced and returned.
    pub fn offer(&self, offer: SkillOffer) -> Option<SkillOffer> {
        let mut g = self
            .state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        g.incoming.replace(offer)
    }

    /// The version the loop swapped out, to drop outside the loop.
    pub fn take_retired(&self) -> Option<SkillOffer> {
        let mut g = self
            .state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        g.retired.take()
    }

    /// Whether an offer waits to be taken.
    pub fn pending(&self) -> bool {
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .incoming
            .is_some()
    }

    /// Report `event` (an adaptation's decision) for the log; it is logged at the next tick
    /// the loop finds the slot free. `false` when the buffer is full (16 reports not yet
    /// logged: the report is lost, and the adapting thread says so in its own record).
    pub fn report(&self, event: Event) -> bool {
        let mut g = self
            .state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let before = g.reports.dropped();
        g.reports.push(event);
        g.reports.dropped() == before
    }

    /// From the loop: move the waiting reports into `events` if the slot is free right now.
    /// Never waits, never allocates.
    pub fn drain_reports(&self, events: &mut Events) {
        let Ok(mut g) = self.state.try_lock() else {
            return;
        };
        if g.reports.is_empty() && g.reports.dropped() == 0 {
            return;
        }
        for e in g.reports.iter() {
            events.push(*e);
        }
        g.reports = Events::default();
    }

    /// From the loop: if an offer waits, the slot is free right now and the last retired
    /// version has been collected, exchange `current` (version `*version`) for the offer.
    /// Never waits, never allocates or frees.
    pub fn try_swap(
        &self,
        current: &mut Box<dyn Primitive + Send>,
        version: &mut (u32, SkillMethod),
    ) -> bool {
        let Ok(mut g) = self.state.try_lock() else {
            return false;
        };
        if g.retired.is_some() {
            return false;
        }
        let Some(offer) = g.incoming.take() else {
            return false;
        };
        let old = std::mem::replace(current, offer.primitive);
        g.retired = Some(SkillOffer {
            version: version.0,
            primitive: old,
            method: version.1,
        });
        *version = (offer.version, offer.method);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tick::AdaptVerdict;

    fn decision(version: u32) -> Event {
        Event::Adapted {
            verdict: AdaptVerdict::Accepted,
            version,
            method: SkillMethod::ReRegister,
        }
    }

    #[test]
    fn reports_reach_the_tick_once_in_order_and_a_full_buffer_refuses_instead_of_growing() {
        let slot = SkillSlot::new();
        assert!(slot.report(decision(2)));
        assert!(slot.report(decision(3)));
        let mut events = Events::default();
        slot.drain_reports(&mut events);
        let got: Vec<Event> = events.iter().copied().collect();
        assert_eq!(got, vec![decision(2), decision(3)]);
        let mut again = Events::default();
        slot.drain_reports(&mut again);
        assert!(again.is_empty());
        for v in 0..Events::CAPACITY as u32 {
            assert!(slot.report(decision(v)));
        }
        assert!(!slot.report(decision(99)));
    }

    #[test]
    fn a_busy_slot_leaves_the_reports_for_a_later_tick() {
        let slot = SkillSlot::new();
        assert!(slot.report(decision(2)));
        let mut events = Events::default();
        {
            let _held = slot.state.lock().unwrap_or_else(|e| e.into_inner());
            slot.drain_reports(&mut events);
        }
        assert!(events.is_empty());
        slot.drain_reports(&mut events);
        assert_eq!(events.len(), 1);
    }
}
