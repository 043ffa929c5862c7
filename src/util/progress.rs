//! Progress on stderr, the one home of it: on a terminal, indicatif bars; otherwise plain log
//! lines. Two shapes share it: `Steps` for one run (`dembal sim`: steps done, simulated time,
//! particles, a log line every 10 s off a terminal), and `Reporter` for a matrix (`dembal
//! run`: runs done, failed, ETA, a line per run in flight; a plain line per finished or
//! failed run; failures printed when they happen). The runner runs the simulator quietly: a
//! run's own bar would fight with the matrix's.

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// A bar with the house's layout: `{prefix} [elapsed] bar pos/len UNIT {msg} (eta)`.
fn bar(len: u64, unit: &str, prefix: &str) -> ProgressBar {
    let b = ProgressBar::new(len);
    b.set_style(
        ProgressStyle::with_template(&format!(
            "{{prefix}} [{{elapsed_precise}}] {{wide_bar}} {{pos}}/{{len}} {unit} {{msg}} (eta {{eta}})"
        ))
        .expect("valid template"),
    );
    b.set_prefix(prefix.to_string());
    b
}

/// Progress of one run: a bar on a terminal, a plain line every 10 s otherwise.
pub struct Steps {
    bar: Option<ProgressBar>,
    plain: bool,
    last_log: Instant,
    label: String,
}

impl Steps {
    pub fn new(label: &str, total_steps: u64, quiet: bool) -> Self {
        let tty = std::io::stderr().is_terminal();
        Steps {
            bar: (!quiet && tty).then(|| bar(total_steps, "steps", label)),
            plain: !quiet && !tty,
            last_log: Instant::now(),
            label: label.to_string(),
        }
    }

    pub fn update(&mut self, step: u64, total: u64, time: f64, particles: usize) {
        if let Some(b) = &self.bar {
            b.set_position(step);
            b.set_message(format!("t = {time:.4} s, {particles} particles"));
        } else if self.plain && (self.last_log.elapsed().as_secs_f64() > 10.0 || step == total) {
            self.last_log = Instant::now();
            eprintln!(
                "[{}] step {step}/{total}, t = {time:.5} s, {particles} particles",
                self.label
            );
        }
    }

    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

pub struct Reporter {
    multi: Option<MultiProgress>,
    matrix: Option<ProgressBar>,
    quiet: bool,
    todo: u64,
    done: AtomicU64,
    failed: AtomicU64,
    start: Instant,
}

/// The line of one run in flight (nothing in plain mode).
pub struct RunLine(Option<ProgressBar>);

impl Reporter {
    /// `todo` runs to do; bars only when stderr is a terminal and not `quiet`.
    pub fn new(todo: u64, quiet: bool) -> Self {
        let tty = std::io::stderr().is_terminal();
        let (multi, matrix) = if tty && !quiet {
            let multi = MultiProgress::with_draw_target(ProgressDrawTarget::stderr());
            let bar = multi.add(bar(todo, "runs", "matrix"));
            bar.set_message("0 failed");
            bar.enable_steady_tick(Duration::from_millis(500));
            (Some(multi), Some(bar))
        } else {
            (None, None)
        };
        Reporter {
            multi,
            matrix,
            quiet,
            todo,
            done: AtomicU64::new(0),
            failed: AtomicU64::new(0),
            start: Instant::now(),
        }
    }

    /// A message above the bars (or a plain line).
    pub fn println(&self, msg: &str) {
        match &self.multi {
            Some(m) => {
                let _ = m.println(msg);
            }
            None if !self.quiet => eprintln!("{msg}"),
            None => {}
        }
    }

    /// A message that is printed even when quiet (failures).
    pub fn alert(&self, msg: &str) {
        match &self.multi {
            Some(m) => {
                let _ = m.println(msg);
            }
            None => eprintln!("{msg}"),
        }
    }

    pub fn run_started(&self, id: &str, label: &str, steps: u64) -> RunLine {
        let Some(m) = &self.multi else {
            return RunLine(None);
        };
        let bar = m.add(ProgressBar::new_spinner());
        bar.set_style(
            ProgressStyle::with_template("  {spinner} {prefix} [{elapsed_precise}] {msg}")
                .expect("valid template"),
        );
        bar.set_prefix(id.to_string());
        bar.set_message(format!("{label} ({steps} steps)"));
        bar.enable_steady_tick(Duration::from_millis(200));
        RunLine(Some(bar))
    }

    /// Counts a finished run; `error` is the failure, if any.
    pub fn run_finished(
        &self,
        line: RunLine,
        id: &str,
        label: &str,
        secs: f64,
        error: Option<&str>,
    ) {
        if let Some(b) = line.0 {
            b.finish_and_clear();
            if let Some(m) = &self.multi {
                m.remove(&b);
            }
        }
        let n = self.done.fetch_add(1, Ordering::SeqCst) + 1;
        let failed = if error.is_some() {
            self.failed.fetch_add(1, Ordering::SeqCst) + 1
        } else {
            self.failed.load(Ordering::SeqCst)
        };
        match error {
            Some(e) => self.alert(&format!(
                "[{n}/{}] FAILED {id} [{label}] after {secs:.1} s: {e}",
                self.todo
            )),
            None if self.multi.is_none() => {
                let elapsed = self.start.elapsed().as_secs_f64();
                let eta = elapsed / n as f64 * (self.todo - n) as f64;
                self.println(&format!("[{n}/{}] ok {id} [{label}] {secs:.1} s (elapsed {elapsed:.0} s, eta {eta:.0} s)", self.todo));
            }
            None => {}
        }
        if let Some(b) = &self.matrix {
            b.inc(1);
            b.set_message(format!("{failed} failed"));
        }
    }

    pub fn finish(&self) {
        if let Some(b) = &self.matrix {
            b.finish_and_clear();
        }
    }
}
