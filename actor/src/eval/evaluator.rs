//! One evaluator for both tasks: a test is a number of seeded runs of one policy
//! ([`TestRuns`]: push-grasp's protocol runs, pick-place's episodes); [`evaluate`] plays
//! them in order, reports every event inside a run and every finished run, and stops
//! early when asked.

use super::error::EvalError;

/// One task's test: how many runs it has and how to play one of them.
pub trait TestRuns {
    /// What a finished run reports.
    type Run;
    /// What happens inside a run, as it happens (push-grasp: every action).
    type Event<'a>;

    /// How many runs the test has.
    fn runs(&self) -> usize;

    /// Plays run `run` (its scene and its draws follow from the test's seed and `run`);
    /// `on_event` sees what happens inside it, `stop` may end it early.
    fn play<E: From<EvalError>>(
        &mut self,
        run: usize,
        on_event: &mut impl FnMut(Self::Event<'_>) -> Result<(), E>,
        stop: &dyn Fn() -> bool,
    ) -> Result<Self::Run, E>;
}

/// A test without events inside a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoEvent {}

/// Plays every run of `test` in order. `on_event` sees the events inside each run,
/// `on_run` each finished run (and every one so far); `stop` ends the test after the
/// current run. Returns what every played run reported.
pub fn evaluate<T: TestRuns, E: From<EvalError>>(
    test: &mut T,
    on_event: &mut impl FnMut(T::Event<'_>) -> Result<(), E>,
    on_run: &mut impl FnMut(&T::Run, &[T::Run]) -> Result<(), E>,
    stop: &dyn Fn() -> bool,
) -> Result<Vec<T::Run>, E> {
    let mut runs = Vec::with_capacity(test.runs());
    for run in 0..test.runs() {
        if run > 0 && stop() {
            break;
        }
        let done = test.play(run, on_event, stop)?;
        runs.push(done);
        if let Some(last) = runs.last() {
            on_run(last, &runs)?;
        }
    }
    Ok(runs)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs that report their index and count their events.
    struct Counting {
        runs: usize,
        events_per_run: usize,
    }

    impl TestRuns for Counting {
        type Run = usize;
        type Event<'a> = usize;
        fn runs(&self) -> usize {
            self.runs
        }
        fn play<E: From<EvalError>>(
            &mut self,
            run: usize,
            on_event: &mut impl FnMut(usize) -> Result<(), E>,
            _stop: &dyn Fn() -> bool,
        ) -> Result<usize, E> {
            for i in 0..self.events_per_run {
                on_event(i)?;
            }
            Ok(run)
        }
    }

    /// Every run is played in order and reported with the ones before it; a stop
    /// request ends the test after the current run, never before the first.
    #[test]
    fn plays_every_run_in_order_until_stopped() {
        let mut test = Counting {
            runs: 4,
            events_per_run: 3,
        };
        let (mut events, mut seen) = (0, vec![]);
        let runs = evaluate::<_, EvalError>(
            &mut test,
            &mut |_| {
                events += 1;
                Ok(())
            },
            &mut |r, all| {
                seen.push((*r, all.len()));
                Ok(())
            },
            &|| false,
        )
        .unwrap();
        assert_eq!(runs, vec![0, 1, 2, 3]);
        assert_eq!(events, 12);
        assert_eq!(seen, vec![(0, 1), (1, 2), (2, 3), (3, 4)]);
        let stopped =
            evaluate::<_, EvalError>(&mut test, &mut |_| Ok(()), &mut |_, _| Ok(()), &|| true)
                .unwrap();
        assert_eq!(stopped, vec![0]);
    }
}
