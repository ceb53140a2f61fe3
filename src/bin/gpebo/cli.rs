//! The `gpebo` command line: raw arguments are parsed once by clap into [`Cli`], each command
//! runs library code and returns an exit code. Exit codes: 0 success, 1 the job ran and
//! failed (no immersion, verification failed, a check found wrong rows), 2 bad input or usage.

use clap::{Args, Parser, Subcommand};
use gpebo::design::{design, Design};
use gpebo::diagnostics::{to_report, InputError};
use gpebo::expr::limits;
use gpebo::immersion::check::check_proposed;
use gpebo::immersion::{ImmersionError, Options};
use gpebo::model::{parse_model, Model};
use gpebo::report::{self, Format};
use std::process::ExitCode;
use std::sync::Arc;

/// Success.
pub const EXIT_OK: u8 = 0;
/// The job ran and failed.
pub const EXIT_FAILED: u8 = 1;
/// Bad input or usage.
pub const EXIT_INPUT: u8 = 2;

/// Writes one line to stderr, escaped for the terminal; a failing stderr is ignored (there
/// is nowhere left to report it, and a panic would be worse).
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let line = format!($($arg)*);
        let _ = writeln!(std::io::stderr(), "{}", gpebo::escape::terminal(&line));
        if let Some(h) = line
            .starts_with("error")
            .then(|| $crate::cli::flag_hint(&line))
            .flatten()
        {
            let _ = writeln!(std::io::stderr(), "help: {h}");
        }
    }};
}

/// The flag that answers a library error, for the command line (the library names the
/// option, not the flag).
pub(crate) fn flag_hint(message: &str) -> Option<&'static str> {
    if message.contains("replaced only as a whole") {
        Some("pass --force to replace them")
    } else if message.contains("term limit") {
        Some("raise it with --max-terms")
    } else if message.contains("(max_degree)") {
        Some("raise it with --max-degree")
    } else if message.contains("(max_extra)") {
        Some("raise it with --max-extra")
    } else {
        None
    }
}
pub(crate) use say;

/// The report format, as an argument.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FormatArg {
    /// Plain text for a terminal.
    Text,
    /// LaTeX (amsmath) to paste into a paper.
    Latex,
    /// JSON for other tools.
    Json,
}

impl From<FormatArg> for Format {
    fn from(f: FormatArg) -> Format {
        match f {
            FormatArg::Text => Format::Text,
            FormatArg::Latex => Format::Latex,
            FormatArg::Json => Format::Json,
        }
    }
}

/// gpebo: from a nonlinear model to a verified state-affine immersion, GPEBO observer and
/// regression equation.
#[derive(Parser, Debug)]
#[command(name = "gpebo", version, about, long_about = None, after_help = "Examples:\n  gpebo models\n  gpebo design models/maglev.toml\n  gpebo design pmsm --format json\n  gpebo check remark4\n  gpebo immerse levine_marino --format latex")]
pub struct Cli {
    /// Output format of reports.
    #[arg(long, global = true, value_enum, default_value_t = FormatArg::Text)]
    pub format: FormatArg,
    /// Print nothing but errors (the exit code tells the outcome).
    #[arg(long, short, global = true)]
    pub quiet: bool,
    /// The command.
    #[command(subcommand)]
    pub command: Command,
}

/// The commands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// List the bundled models (from the paper).
    #[command(after_help = "Example:\n  gpebo models --format json")]
    Models,
    /// Find and verify an immersion z = col(x, phi(x)), dz/dt = W z + L.
    #[command(after_help = "Example:\n  gpebo immerse models/bernard_7_1.toml --max-degree 4")]
    Immerse(ModelArgs),
    /// Immersion + GPEBO + regression equation + structure, all verified.
    #[command(
        after_help = "Examples:\n  gpebo design models/maglev.toml\n  gpebo design my_system.toml --format latex > derivation.tex"
    )]
    Design(ModelArgs),
    /// Verify the model's [proposed] immersion; show each wrong row with a counterexample.
    #[command(after_help = "Example:\n  gpebo check models/remark4.toml")]
    Check(ModelArgs),
    /// Simulate plant + observer + estimator + controller; write CSV, plots and a summary.
    #[command(
        after_help = "Examples:\n  gpebo simulate scenarios/prismatic_robot.toml --out out/robot\n  gpebo simulate scenarios/maglev.toml --out out/maglev --force --format json"
    )]
    Simulate(SimulateArgs),
    /// Write a commented model and scenario template (NAME.toml, NAME.scenario.toml) that run as written.
    #[command(
        after_help = "Example:\n  gpebo new my_system && gpebo design my_system.toml && gpebo simulate my_system.scenario.toml --out out/my_system"
    )]
    New(NewArgs),
    /// Print a shell completion script.
    #[command(
        after_help = "Example:\n  gpebo completions bash > ~/.local/share/bash-completion/completions/gpebo"
    )]
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
    /// Estimate the states (and θ) of MODEL from a logged CSV of t, inputs, outputs: online
    /// (causal) or, with --batch, from the whole log with ±2σ bands.
    #[command(
        after_help = "Examples:\n  gpebo estimate levine_marino --data rig.csv --out out/est\n  gpebo estimate models/maglev.toml --data log.csv --batch --out out/batch --map y=coil_current\n\nExit codes: 0 done; 1 the estimation ran and failed (a state became non-finite, a non-separable regression with --batch); 2 bad input (bad data in the log, with file, line and column; bad flags; the --out folder)."
    )]
    Estimate(Box<EstimateArgs>),
    /// Excitation along a simulated trajectory: Gramian, interval excitation, identifiability.
    #[command(
        after_help = "Example:\n  gpebo excitation scenarios/prismatic_robot.toml --window 1 --delta 1e-3 --out out/robot"
    )]
    Excitation(ExcitationArgs),
    /// Generate the observer's step as C99 or no_std Rust (verified equal to the runtime).
    #[command(
        after_help = "Examples:\n  gpebo codegen scenarios/prismatic_robot.toml --lang c --out out/robot_c --dt 1e-4\n  gpebo codegen maglev --lang rust --out out/maglev_rs --dt 1e-3 --estimator ls+drem:gamma=100"
    )]
    Codegen(crate::codegen::CodegenArgs),
    /// Monte Carlo runs of a scenario on all cores: drawn initial errors, plant parameters and
    /// noise seeds; runs.csv (one row per run) and sweep.json.
    #[command(
        after_help = "Examples:\n  gpebo sweep scenarios/prismatic_robot.toml --runs 200 --vary 'x0_hat=ball(0.1|1|10)' --out out/sweep\n  gpebo sweep scenarios/maglev.toml --runs 100 --vary 'x0_hat=rel(0.1|0.5)' --vary 'R=uniform(2.4,2.6)' --shard 0/4 --out out/shard0\n\nA specification is TARGET=DISTRIBUTION: x0_hat=ball(r) | box(lo,hi) | rel(r), X_hat=uniform(lo,hi) for one state's error, PARAM=uniform(lo,hi) for a plant parameter; sizes may list levels separated by | (run k uses level k mod L). Run k's draws depend only on --seed and k (not on threads or shards). Exit codes: 0 done (failed runs are rows, not errors); 1 a write failed; 2 bad input."
    )]
    Sweep(SweepArgs),
    /// The same sweep for several observers (gpebo, ekf, ukf) over the same draws: one table.
    #[command(
        after_help = "Example:\n  gpebo compare scenarios/prismatic_robot_compare.toml --with gpebo,ekf,ukf --runs 200 --vary 'x0_hat=ball(0.1|1|10|100)' --out out/compare"
    )]
    Compare(CompareArgs),
    /// Merge the outputs of `sweep --shard i/N` into what one unsharded sweep writes.
    #[command(
        after_help = "Example:\n  gpebo merge out/shard0 out/shard1 out/shard2 out/shard3 --out out/sweep\n\nThe rows of runs.csv come out in the order of the run index, byte for byte as one unsharded run writes them; every run must be in exactly one shard."
    )]
    Merge(MergeArgs),
}

/// Arguments of `merge`.
#[derive(Args, Debug, Clone)]
pub struct MergeArgs {
    /// The shards' output folders (each with runs.csv and sweep.json).
    #[arg(required = true)]
    pub dirs: Vec<std::path::PathBuf>,
    /// Where results go.
    #[command(flatten)]
    pub output: OutputDir,
}

/// What a sweep draws and how it runs.
#[derive(Args, Debug, Clone)]
pub struct SweepOptions {
    /// Runs in the whole sweep (all shards).
    #[arg(long)]
    pub runs: usize,
    /// What to vary, TARGET=DISTRIBUTION (repeatable); see below.
    #[arg(long, value_name = "SPEC")]
    pub vary: Vec<String>,
    /// Seed of the draws.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Run only shard i of N (0 <= i < N): the runs k with k mod N = i.
    #[arg(long, value_name = "i/N")]
    pub shard: Option<String>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Also write every run's samples (trajectories.csv: a column `run`, then the columns of
    /// simulation.csv); memory grows with runs × samples.
    #[arg(long)]
    pub keep_trajectories: bool,
}

/// Arguments of `sweep`.
#[derive(Args, Debug, Clone)]
pub struct SweepArgs {
    /// Scenario file (TOML).
    pub scenario: String,
    /// The draws.
    #[command(flatten)]
    pub sweep: SweepOptions,
    /// Where results go.
    #[command(flatten)]
    pub output: OutputDir,
}

/// Arguments of `compare`.
#[derive(Args, Debug, Clone)]
pub struct CompareArgs {
    /// Scenario file (TOML) with x0_hat, P0, Q, R in [observer].
    pub scenario: String,
    /// The observers, comma-separated.
    #[arg(long, default_value = "gpebo,ekf,ukf")]
    pub with: String,
    /// The draws.
    #[command(flatten)]
    pub sweep: SweepOptions,
    /// Where results go.
    #[command(flatten)]
    pub output: OutputDir,
}

/// Arguments of `new`.
#[derive(Args, Debug, Clone)]
pub struct NewArgs {
    /// Name of the system (letters, digits, `_`, `-`): writes NAME.toml and NAME.scenario.toml.
    pub name: String,
    /// Directory to write into.
    #[arg(long, default_value = ".")]
    pub dir: std::path::PathBuf,
    /// Overwrite existing files.
    #[arg(long)]
    pub force: bool,
}

/// Arguments of `excitation`.
#[derive(Args, Debug, Clone)]
pub struct ExcitationArgs {
    /// Scenario file (TOML).
    pub scenario: String,
    /// Length of the sliding window of the Gramian, in seconds.
    #[arg(long, default_value_t = 1.0)]
    pub window: f64,
    /// delta of the interval-excitation test: lambda_min(int_0^t psi^T psi) > delta.
    #[arg(long, default_value_t = 1e-3)]
    pub delta: f64,
    /// Where results go.
    #[command(flatten)]
    pub output: OutputDir,
}

/// Arguments of `simulate`.
#[derive(Args, Debug, Clone)]
pub struct SimulateArgs {
    /// Scenario file (TOML).
    pub scenario: String,
    /// Also write the measured signals as a log (t, inputs, outputs with the scenario's
    /// noise, then the true states x1_true, ... that `gpebo estimate` ignores) to FILE.
    #[arg(long, value_name = "FILE")]
    pub log: Option<std::path::PathBuf>,
    /// Where results go.
    #[command(flatten)]
    pub output: OutputDir,
}

/// Arguments of `estimate`.
#[derive(Args, Debug, Clone)]
pub struct EstimateArgs {
    /// The model and the design's options.
    #[command(flatten)]
    pub model: ModelArgs,
    /// The log: CSV with a header, a time column and one column per model input and output.
    #[arg(long, value_name = "FILE")]
    pub data: std::path::PathBuf,
    /// Where results go.
    #[command(flatten)]
    pub output: OutputDir,
    /// A TOML file with an [estimator] table (the keys of a scenario's).
    #[arg(long, value_name = "TOML", conflicts_with_all = ["estimator", "batch"])]
    pub config: Option<std::path::PathBuf>,
    /// The online estimator, with default gains (finite-time when neither this nor --config).
    #[arg(long, value_name = "KIND", conflicts_with = "batch")]
    pub estimator: Option<String>,
    /// ξ(0), one value per coordinate of z, comma-separated (default: zeros).
    #[arg(long, value_name = "a,b,...", allow_hyphen_values = true)]
    pub xi0: Option<String>,
    /// Name of the time column.
    #[arg(long, default_value = "t", value_name = "NAME")]
    pub time: String,
    /// Read a model signal from another column: --map y=coil_current (repeatable).
    #[arg(long = "map", value_name = "SIGNAL=COLUMN")]
    pub map: Vec<String>,
    /// The delimiter: `,`, `;` or `tab` (default: detected from the header).
    #[arg(long)]
    pub delimiter: Option<String>,
    /// The signals between samples: `zoh` (zero-order hold) or `linear`.
    #[arg(long, default_value = "zoh")]
    pub interp: String,
    /// Accept steps more than 10 times the median step.
    #[arg(long)]
    pub allow_gaps: bool,
    /// Fit θ over the whole log (constant θ), then x̂(t) from the first sample, with ±2σ bands.
    #[arg(long)]
    pub batch: bool,
    /// With --batch: only samples with t0 <= t <= t1 enter the fit.
    #[arg(
        long,
        value_name = "t0,t1",
        allow_hyphen_values = true,
        requires = "batch"
    )]
    pub window: Option<String>,
    /// The longest integration step between samples (default: one RK4 step per interval).
    #[arg(long, value_name = "H")]
    pub max_step: Option<f64>,
}

/// The output directory of a command that writes files.
#[derive(Args, Debug, Clone)]
pub struct OutputDir {
    /// Directory for the results (created if missing).
    #[arg(long, default_value = "out")]
    pub out: std::path::PathBuf,
    /// Overwrite results already in the output directory.
    #[arg(long)]
    pub force: bool,
    /// Skip the figures.
    #[arg(long)]
    pub no_plots: bool,
}

/// A model and the bounds of the search.
#[derive(Args, Debug, Clone)]
pub struct ModelArgs {
    /// Model file (TOML), or the name of a bundled model (see `gpebo models`).
    pub model: String,
    /// Most extra coordinates phi the search may add.
    #[arg(long, default_value_t = 16)]
    pub max_extra: usize,
    /// Highest degree of a coordinate monomial.
    #[arg(long, default_value_t = 8)]
    pub max_degree: u32,
    /// Most terms one expression may have while expanding (at least 1).
    #[arg(long, default_value_t = limits::DEFAULT_MAX_TERMS, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub max_terms: usize,
    /// Ignore the model's [proposed] phi and search for coordinates from scratch.
    #[arg(long)]
    pub ignore_proposed: bool,
    /// Random points of the numeric verification.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub points: u64,
    /// Seed of the random points.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Derive the regression without using the structure of Phi (the paper's form).
    #[arg(long)]
    pub unstructured: bool,
    /// Leave out the relations the coordinates imply by themselves (sin^2 + cos^2 = 1,
    /// exp(a) exp(-a) = 1, a coordinate that is a product of others).
    #[arg(long)]
    pub no_auto_relations: bool,
    /// Leave the linear terms c*y of a state measured directly (y = a*x_i) in L (an output
    /// injection) instead of writing them into W as (c/a)*x_i, the paper's form; for a
    /// constant W this moves its eigenvalues (`design` says when that would stop Phi's growth).
    #[arg(long)]
    pub measured_in_l: bool,
}

impl ModelArgs {
    pub(crate) fn options(&self) -> Options {
        Options {
            max_extra: self.max_extra,
            max_degree: self.max_degree,
            use_proposed: !self.ignore_proposed,
            points: self.points as usize,
            seed: self.seed,
            structured_regression: !self.unstructured,
            implied_relations: !self.no_auto_relations,
            max_terms: self.max_terms,
            measured_in_w: !self.measured_in_l,
        }
    }
}

/// A model by path or bundled name (see [`gpebo::model::resolve`]).
pub fn resolve_model(arg: &str) -> Result<Model, InputError> {
    gpebo::model::resolve(arg)
}

/// Runs the CLI with parsed arguments.
pub fn run(cli: Cli) -> ExitCode {
    let out = Output::new(cli.format.into(), cli.quiet);
    let code = match &cli.command {
        Command::Models => models(&out),
        Command::Immerse(a) => with_model(&out, a, |m| run_design(&out, m, a, false)),
        Command::Design(a) => with_model(&out, a, |m| run_design(&out, m, a, true)),
        Command::Check(a) => with_model(&out, a, |m| run_check(&out, m, a)),
        Command::Simulate(a) => crate::simulate::run(&out, a),
        Command::Excitation(a) => crate::simulate::excitation(&out, a),
        Command::Estimate(a) => crate::estimate::run(&out, a),
        Command::New(a) => new_template(&out, a),
        Command::Codegen(a) => crate::codegen::run(&out, a),
        Command::Sweep(a) => crate::sweep::sweep(&out, a),
        Command::Compare(a) => crate::sweep::compare(&out, a),
        Command::Merge(a) => crate::sweep::merge(&out, a),
        Command::Completions { shell } => {
            use clap::CommandFactory;
            let mut script = Vec::new();
            clap_complete::generate(*shell, &mut Cli::command(), "gpebo", &mut script);
            out.write_stdout(&script);
            EXIT_OK
        }
    };
    ExitCode::from(out.finish(code))
}

/// What happened to standard output.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Stdout {
    Fine,
    /// The reader went away (`| head -1`): stop writing, quietly, as ripgrep does.
    Closed,
    /// Writing failed (a full device): reported once, exit code 1.
    Failed,
}

pub(crate) struct Output {
    pub(crate) format: Format,
    pub(crate) quiet: bool,
    stdout: std::cell::Cell<Stdout>,
}

impl Output {
    pub(crate) fn new(format: Format, quiet: bool) -> Output {
        Output {
            format,
            quiet,
            stdout: std::cell::Cell::new(Stdout::Fine),
        }
    }

    /// The exit code, raised to [`EXIT_FAILED`] when the report could not be written.
    fn finish(&self, code: u8) -> u8 {
        use std::io::Write as _;
        if self.stdout.get() == Stdout::Fine {
            if let Err(e) = std::io::stdout().flush() {
                self.stdout_error(&e);
            }
        }
        match self.stdout.get() {
            Stdout::Failed => code.max(EXIT_FAILED),
            _ => code,
        }
    }

    fn stdout_error(&self, e: &std::io::Error) {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            self.stdout.set(Stdout::Closed);
        } else {
            self.stdout.set(Stdout::Failed);
            say!(
                "error: cannot write the report to standard output: {}",
                gpebo::files::describe(e)
            );
        }
    }

    /// Every byte of the report goes through here: errors never panic.
    pub(crate) fn write_stdout(&self, bytes: &[u8]) {
        use std::io::Write as _;
        if self.stdout.get() != Stdout::Fine {
            return;
        }
        let mut lock = std::io::stdout().lock();
        if let Err(e) = lock.write_all(bytes).and_then(|()| lock.flush()) {
            drop(lock);
            self.stdout_error(&e);
        }
    }

    pub(crate) fn print(&self, text: &str) {
        if !self.quiet {
            let mut t = gpebo::escape::terminal(text).into_owned();
            if !t.ends_with('\n') {
                t.push('\n');
            }
            self.write_stdout(t.as_bytes());
        }
    }

    pub(crate) fn json(&self, v: &serde_json::Value) {
        if !self.quiet {
            let mut t = serde_json::to_string_pretty(v).unwrap_or_default();
            t.push('\n');
            self.write_stdout(t.as_bytes());
        }
    }

    pub(crate) fn input_error(&self, e: &InputError) -> u8 {
        use std::io::Write as _;
        if self.format == Format::Json && !self.quiet {
            self.json(&serde_json::json!({"error": e.message, "location": e.location(), "file": e.path, "line": e.line, "column": e.column, "help": e.help}));
        }
        let _ = writeln!(std::io::stderr(), "{:?}", to_report(e));
        if let Some(h) = flag_hint(&e.message) {
            let _ = writeln!(std::io::stderr(), "help: {h}");
        }
        EXIT_INPUT
    }
}

pub(crate) fn with_model(out: &Output, a: &ModelArgs, f: impl FnOnce(&Model) -> u8) -> u8 {
    limits::with_max_terms(a.max_terms, || match resolve_model(&a.model) {
        Ok(m) => f(&m),
        Err(e) => out.input_error(&e),
    })
}

fn models(out: &Output) -> u8 {
    let mut rows = Vec::new();
    for (name, text) in gpebo::model::bundled::MODELS {
        match parse_model(name, Arc::new(text.to_string())) {
            Ok(m) => rows.push((name.to_string(), m)),
            Err(e) => return out.input_error(&e),
        }
    }
    match out.format {
        Format::Json => out.json(&serde_json::Value::Array(
            rows.iter()
                .map(|(n, m)| serde_json::json!({"name": n, "title": m.name, "n": m.n(), "inputs": m.inputs.len(), "outputs": m.outputs.len(), "citation": m.citation}))
                .collect(),
        )),
        _ => {
            let mut s = String::new();
            for (n, m) in &rows {
                s.push_str(&format!("{n:<16} n={}  {}\n", m.n(), m.name));
            }
            s.push_str("\nrun e.g. `gpebo design maglev`; the files are in models/ of the source tree\n");
            out.print(&s);
        }
    }
    EXIT_OK
}

fn run_design(out: &Output, m: &Model, a: &ModelArgs, full: bool) -> u8 {
    match design(m, &a.options()) {
        Ok(d) => {
            print_design(out, &d, full);
            let ok = if full {
                d.verified()
            } else {
                d.immersion.verification.verified
            };
            if ok {
                EXIT_OK
            } else {
                say!("error: the design did not pass verification (see the report)");
                EXIT_FAILED
            }
        }
        Err(e) => design_error(out, m, e),
    }
}

fn print_design(out: &Output, d: &Design, full: bool) {
    match out.format {
        Format::Text => out.print(&report::design_text(d, full)),
        Format::Json => out.json(&report::design_json(d, full)),
        Format::Latex => out.print(&report::design_latex(d)),
    }
    // The text report carries its own warning lines; JSON and LaTeX go to files, so the
    // warning goes to the terminal.
    if full && out.format != Format::Text {
        let m = &d.model;
        for i in d.reconstruction.not_delivered() {
            say!(
                "warning: the observer does not deliver {}: {}",
                m.name_of(m.states[i]),
                d.reconstruction.states[i].note
            );
        }
    }
}

pub(crate) fn design_error(out: &Output, m: &Model, e: ImmersionError) -> u8 {
    match e {
        ImmersionError::NotClosed(nc) => {
            match out.format {
                Format::Json => out.json(&report::not_closed_json(m, &nc)),
                _ => {
                    if !out.quiet {
                        use std::io::Write as _;
                        let text = report::not_closed_text(m, &nc);
                        let _ = write!(std::io::stderr(), "{}", gpebo::escape::terminal(&text));
                        if let Some(h) = flag_hint(&text) {
                            let _ = writeln!(std::io::stderr(), "help: {h}");
                        }
                    }
                }
            }
            EXIT_FAILED
        }
        other => {
            let msg = format!("{}: {other}", m.path);
            if out.format == Format::Json {
                out.json(&serde_json::json!({"model": m.name, "file": m.path, "closed": false, "error": other.to_string()}));
            }
            say!("error: {msg}");
            if matches!(other, ImmersionError::BadProposed { .. }) {
                EXIT_INPUT
            } else {
                EXIT_FAILED
            }
        }
    }
}

fn run_check(out: &Output, m: &Model, a: &ModelArgs) -> u8 {
    if m.proposed.is_none() {
        let e = InputError::file(&m.path, "the model has no [proposed] block to check")
            .with_help("add [proposed] with phi (and W, L) as printed where you found them");
        return out.input_error(&e);
    }
    match check_proposed(m, &a.options()) {
        Ok(r) => {
            match out.format {
                Format::Json => out.json(&report::check_json(m, &r)),
                _ => out.print(&report::check_text(m, &r)),
            }
            if r.wrong.is_empty() && r.derive_error.is_none() {
                EXIT_OK
            } else {
                EXIT_FAILED
            }
        }
        Err(e) => design_error(out, m, e),
    }
}

fn new_template(out: &Output, a: &NewArgs) -> u8 {
    let ok = !a.name.is_empty()
        && a.name.len() <= 64
        && a.name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if !ok {
        say!(
            "error: `{}` is not a usable name: use letters, digits, `_` and `-` (at most 64)",
            a.name
        );
        return EXIT_INPUT;
    }
    let model = a.dir.join(format!("{}.toml", a.name));
    let scenario = a.dir.join(format!("{}.scenario.toml", a.name));
    if !a.force {
        for p in [&model, &scenario] {
            if !matches!(gpebo::files::exists(p), Ok(false)) {
                say!(
                    "error: {} exists; pass --force to overwrite it",
                    p.display()
                );
                return EXIT_INPUT;
            }
        }
    }
    if let Err(e) = std::fs::create_dir_all(&a.dir) {
        say!("error: {}: {}", a.dir.display(), gpebo::files::describe(&e));
        return EXIT_FAILED;
    }
    let model_text = include_str!("templates/model.toml").replace("NAME", &a.name);
    let scenario_text = include_str!("templates/scenario.toml").replace("NAME", &a.name);
    // Without --force the rename itself refuses an existing file (no check-then-write race).
    let mode = if a.force {
        gpebo::files::Overwrite::Replace
    } else {
        gpebo::files::Overwrite::Refuse
    };
    for (p, text) in [(&model, model_text), (&scenario, scenario_text)] {
        if let Err(e) = gpebo::files::write_atomic(p, mode, |w| w.write_all(text.as_bytes())) {
            say!("error: {e}");
            return if e.source.kind() == std::io::ErrorKind::AlreadyExists {
                EXIT_INPUT
            } else {
                EXIT_FAILED
            };
        }
    }
    if out.format == Format::Json {
        out.json(&serde_json::json!({"model": model.display().to_string(), "scenario": scenario.display().to_string()}));
    } else {
        out.print(&format!(
            "wrote {} and {}\nnext: gpebo design {}\n      gpebo simulate {} --out out/{}\n",
            model.display(),
            scenario.display(),
            model.display(),
            scenario.display(),
            a.name
        ));
    }
    EXIT_OK
}
