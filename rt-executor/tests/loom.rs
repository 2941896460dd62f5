//! Model check of the slot handoff protocol (`rt_executor::handoff`) with loom.
//!
//! Run with `RUSTFLAGS="--cfg loom" cargo test -p opros-rt-executor --test loom --release`
//! (`scripts/test.sh` does, in a target directory of its own). Without `--cfg loom` this file
//! compiles to nothing: loom's atomics only work inside `loom::model`.
//!
//! The model: one component (its state in a loom `UnsafeCell`, so that any two unsynchronised
//! accesses are reported), its executor E (owner 1) running cycles 0 and 1, a migrator that moves
//! it to a successor E' (owner 2) which then runs cycles 0 and 1 as a successor does (completing
//! what is not done), and a notifier (the port service thread) announcing one event. Under every
//! interleaving loom explores:
//! * no two threads are inside the component at once (loom checks the cell accesses);
//! * each cycle runs exactly once — never twice, never missed;
//! * the event is processed exactly once, by whichever thread held the component.
#![cfg(loom)]

use loom::cell::UnsafeCell;
use loom::sync::Arc;
use loom::thread;
use rt_executor::handoff::{ClaimError, OwnerId, ReleaseStep, SlotWord};

#[derive(Default)]
struct Component {
    last_cycle: Option<u64>,
    runs: Vec<(OwnerId, u64)>,
    events: u32,
}

struct Slot {
    word: SlotWord,
    comp: UnsafeCell<Component>,
}

impl Slot {
    fn release(&self) {
        while self.word.release_step() == ReleaseStep::Pending {
            // SAFETY: the releasing thread still holds BUSY (rule 2).
            self.comp.with_mut(|c| unsafe { (*c).events += 1 });
        }
    }

    /// One executor step for cycle `k` as `owner`, retrying while another thread holds the
    /// component. `false` once the component has moved away.
    fn run_cycle(&self, owner: OwnerId, k: u64) -> bool {
        loop {
            match self.word.try_claim_as(owner) {
                Ok(()) => break,
                Err(ClaimError::Moved) => return false,
                Err(ClaimError::Busy | ClaimError::Control) => thread::yield_now(),
            }
        }
        // SAFETY: BUSY is held (rule 1).
        self.comp.with_mut(|c| unsafe {
            let c = &mut *c;
            if c.last_cycle.is_none_or(|l| l < k) {
                c.last_cycle = Some(k);
                c.runs.push((owner, k));
            }
        });
        self.release();
        true
    }

    fn notify(&self) {
        self.word.announce();
        if self.word.try_claim_any() {
            self.release();
        }
    }
}

#[test]
fn handoff_is_exclusive_runs_each_cycle_once_and_loses_no_event() {
    let mut b = loom::model::Builder::new();
    b.preemption_bound = Some(2);
    b.check(|| {
        let slot = Arc::new(Slot {
            word: SlotWord::new(),
            comp: UnsafeCell::new(Component::default()),
        });
        slot.word.assign_owner(1);

        let e = {
            let s = slot.clone();
            thread::spawn(move || {
                for k in 0..2 {
                    if !s.run_cycle(1, k) {
                        break;
                    }
                }
            })
        };
        let successor = {
            let s = slot.clone();
            thread::spawn(move || {
                assert!(s.word.move_owner(1, 2));
                for k in 0..2 {
                    assert!(s.run_cycle(2, k), "the successor owns the component");
                }
            })
        };
        let notifier = {
            let s = slot.clone();
            thread::spawn(move || s.notify())
        };
        e.join().unwrap();
        successor.join().unwrap();
        notifier.join().unwrap();

        assert!(!slot.word.is_busy());
        assert_eq!(slot.word.owner(), 2);
        slot.comp.with(|c| {
            // SAFETY: every thread has been joined.
            let c = unsafe { &*c };
            let cycles: Vec<u64> = c.runs.iter().map(|r| r.1).collect();
            assert_eq!(
                cycles,
                vec![0, 1],
                "each cycle exactly once, in order: {:?}",
                c.runs
            );
            assert_eq!(c.events, 1, "the event is processed exactly once");
        });
    });
}

#[test]
fn a_move_while_busy_takes_effect_at_the_next_claim() {
    loom::model(|| {
        let slot = Arc::new(Slot {
            word: SlotWord::new(),
            comp: UnsafeCell::new(Component::default()),
        });
        slot.word.assign_owner(1);
        assert!(slot.word.try_claim_as(1).is_ok());
        let mover = {
            let s = slot.clone();
            thread::spawn(move || assert!(s.word.move_owner(1, 2)))
        };
        // SAFETY: BUSY is held by this thread.
        slot.comp.with_mut(|c| unsafe { (*c).runs.push((1, 0)) });
        slot.release();
        mover.join().unwrap();
        assert_eq!(slot.word.try_claim_as(1), Err(ClaimError::Moved));
        assert!(slot.word.try_claim_as(2).is_ok());
    });
}
