//! `knitd plan <design> --out <dir>`: run the design pipeline and write a plan folder.

use std::path::PathBuf;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::pipeline::{self, PlanConfig};
use crate::progress::Progress;

/// Options of `knitd plan`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The design: a bundle folder or its `design.toml`.
    pub design: PathBuf,
    /// The plan folder to write (created if missing).
    #[arg(short, long)]
    pub out: PathBuf,
    /// Pattern library to use instead of the built-in `config/patterns.toml`.
    #[arg(long)]
    pub patterns: Option<PathBuf>,
    /// Machine profiles to use instead of the built-in `config/machines.toml`.
    #[arg(long)]
    pub machines: Option<PathBuf>,
    /// Do not show a progress bar (it is hidden anyway when stderr is not a terminal).
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(args: Args) -> miette::Result<()> {
    let config = PlanConfig::load(args.patterns.as_deref(), args.machines.as_deref())?;
    let bar = TerminalProgress::new(args.quiet);
    let summary = pipeline::plan_to_dir_with(&args.design, &args.out, &config, &bar)?;
    bar.done();
    println!(
        "planned {} into {}",
        summary.design_name,
        args.out.display()
    );
    println!(
        "  {} stitches, {} courses × {} wales, {} yarn region(s)",
        summary.stitches, summary.courses, summary.wales, summary.yarn_regions
    );
    for path in &summary.outputs {
        println!("  {}", path.display());
    }
    Ok(())
}

/// A progress bar on stderr, one stage at a time, with the stage's timing logged when it ends.
struct TerminalProgress {
    bar: ProgressBar,
}

impl TerminalProgress {
    fn new(quiet: bool) -> Self {
        let bar = if quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr())
        };
        bar.set_style(Self::spinner_style());
        bar.enable_steady_tick(Duration::from_millis(200));
        crate::cli::set_progress_bar(Some(bar.clone()));
        TerminalProgress { bar }
    }

    /// A stage that reports its work: a bar with the count.
    fn bar_style() -> ProgressStyle {
        ProgressStyle::with_template("{spinner} {prefix:>14} [{bar:30}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ")
    }

    /// A stage of one indivisible step: a spinner with the time it has taken so far (a bar
    /// at 0/1 for its whole run says nothing).
    fn spinner_style() -> ProgressStyle {
        ProgressStyle::with_template("{spinner} {prefix:>14} {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner())
    }

    fn done(&self) {
        crate::cli::set_progress_bar(None);
        self.bar.finish_and_clear();
    }
}

impl Drop for TerminalProgress {
    fn drop(&mut self) {
        // On an error the bar goes too, before miette prints the report.
        self.done();
    }
}

impl Progress for TerminalProgress {
    fn stage(&self, name: &str, total: u64) {
        // Position and length first, the name last: every redraw shows the new stage whole,
        // never its name over the last stage's count.
        self.bar.set_position(0);
        self.bar.set_length(total.max(1));
        self.bar.set_style(if total > 1 {
            Self::bar_style()
        } else {
            Self::spinner_style()
        });
        self.bar.reset_elapsed();
        self.bar.set_prefix(name.to_string());
    }

    fn advance(&self, done: u64) {
        // A stage whose estimate of its work was low must not show 322/4.
        if done > self.bar.length().unwrap_or(0) {
            self.bar.set_length(done);
        }
        self.bar.set_position(done);
    }

    fn finish_stage(&self, name: &str, seconds: f64) {
        // A stage may finish before its estimate (compensation converging early): it is done.
        if let Some(total) = self.bar.length() {
            self.bar.set_position(total);
        }
        tracing::info!(stage = name, seconds, "stage finished");
    }
}
