//! The CLI fuzz: command lines of `planner-app` (`fuzz/cli-commands.txt`,
//! every subcommand) mutated with hostile numbers, paths and flags (each
//! subcommand's own options, read from its `--help`), each run as its own
//! process under a 4 GB address-space limit and a time limit. A panic, an
//! abort, a signal or a failed allocation is a finding (a clear error or a
//! success is the right answer); a run that outlives its time limit is
//! counted, not failed, since a command may be asked for a long job.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

/// Numbers a mutation puts in place of a number.
const NUMBERS: [&str; 16] = [
    "0",
    "-1",
    "1",
    "2",
    "4097",
    "1000000",
    "18446744073709551615",
    "18446744073709551616",
    "9999999999999999999999",
    "1e308",
    "-1e308",
    "NaN",
    "inf",
    "0.000001",
    "",
    "x",
];

/// Paths a mutation puts in place of a path.
const PATHS: [&str; 10] = [
    "/dev/zero",
    "/dev/null",
    ".",
    "missing",
    "empty",
    "{ds}",
    "{rm}",
    "{frame}",
    "{model}",
    "{detector}",
];

/// Flags a mutation adds, each with a hostile number.
const FLAGS: [&str; 16] = [
    "--k",
    "--frames",
    "--keypoints",
    "--landmarks",
    "--embedding-candidates",
    "--image-candidates",
    "--seed",
    "--noise-px",
    "--epochs",
    "--threads",
    "--dry-run-secs",
    "--min-seen",
    "--track-alpha",
    "--speed",
    "--margin",
    "--body-radii-px",
];

/// A small deterministic generator (xorshift64*), so a run is reproducible
/// from its seed.
pub(crate) struct Rng(pub(crate) u64);

impl Rng {
    pub(crate) fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    pub(crate) fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
    pub(crate) fn pick<'a>(&mut self, items: &[&'a str]) -> &'a str {
        items[self.below(items.len())]
    }
}

/// What the CLI fuzz did.
#[derive(Debug)]
pub struct CliOutcome {
    /// Command lines run.
    pub runs: usize,
    /// Of them, ended by the time limit.
    pub timeouts: usize,
    /// Of them, a clear error (exit status 1 or 2).
    pub errors: usize,
}

/// Builds the fixtures in `work`, then runs mutated command lines for
/// `secs` seconds from `seed`.
pub fn run(root: &Path, app: &Path, secs: u64, seed: u64) -> Result<CliOutcome> {
    let work = root.join("target/fuzz/cli");
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(&work).with_context(|| format!("cannot create {}", work.display()))?;
    let fixtures = Fixtures::make(root, app, &work)?;
    let text = std::fs::read_to_string(root.join("fuzz/cli-commands.txt"))
        .context("cannot read fuzz/cli-commands.txt")?;
    let templates: Vec<&str> = command_lines(&text).collect();
    let options = Options::read(app, &templates)?;
    let regressions =
        std::fs::read_to_string(root.join("fuzz/regressions/cli.txt")).unwrap_or_default();
    let replays: Vec<Vec<String>> = command_lines(&regressions).map(split).collect();
    // Every template once unmutated (they must all work), the regressions,
    // then mutations until the time is up.
    let mut rng = Rng(seed | 1);
    let deadline = Instant::now() + Duration::from_secs(secs);
    let mut outcome = CliOutcome {
        runs: 0,
        timeouts: 0,
        errors: 0,
    };
    let mut i = 0usize;
    loop {
        let (argv, expect) = if i < templates.len() {
            let line = templates[i];
            match line.strip_prefix('!') {
                Some(rest) => (split(rest), Expect::Error),
                None => (split(line), Expect::Success),
            }
        } else if i < templates.len() + replays.len() {
            (replays[i - templates.len()].clone(), Expect::Anything)
        } else if Instant::now() < deadline {
            let line = rng.pick(&templates).trim_start_matches('!');
            let flags = options.of(line);
            (mutate(&split(line), flags, &mut rng), Expect::Anything)
        } else {
            break;
        };
        let out = format!("out{i}");
        let argv: Vec<String> = argv.iter().map(|a| fixtures.fill(a, &out)).collect();
        let verdict = run_one(app, &work, &argv)?;
        outcome.runs += 1;
        match verdict {
            Verdict::Ok if expect != Expect::Error => {}
            Verdict::Ok => bail!(
                "planner-app {} (a line of fuzz/cli-commands.txt marked `!`) succeeded; it must fail",
                argv.join(" ")
            ),
            Verdict::Error(_) if expect != Expect::Success => outcome.errors += 1,
            Verdict::Timeout if expect == Expect::Anything => outcome.timeouts += 1,
            Verdict::Error(log) => bail!(
                "planner-app {} (an unmutated line of fuzz/cli-commands.txt) failed:\n{log}",
                argv.join(" ")
            ),
            Verdict::Timeout => bail!(
                "planner-app {} (an unmutated line of fuzz/cli-commands.txt) ran out of time",
                argv.join(" ")
            ),
            Verdict::Finding(log) => {
                let dir = root.join("target/fuzz/artifacts/cli");
                std::fs::create_dir_all(&dir).ok();
                let saved = dir.join(format!("finding-{seed}-{i}.txt"));
                std::fs::write(&saved, argv.join(" ")).ok();
                bail!(
                    "the CLI fuzz found a failure: planner-app {}\n{log}\n(saved to {})",
                    argv.join(" "),
                    saved.display()
                );
            }
        }
        i += 1;
    }
    Ok(outcome)
}

/// The command lines of a file: trimmed, blank lines and `#` comments left out.
fn command_lines(text: &str) -> impl Iterator<Item = &str> {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
}

fn split(line: &str) -> Vec<String> {
    line.split_whitespace().map(str::to_owned).collect()
}

/// Each subcommand's options (`--name` words of its `--help`), by its
/// path (`dataset collect`, `plan`).
struct Options(Vec<(String, Vec<String>)>);

impl Options {
    /// The options of every subcommand `templates` use.
    fn read(app: &Path, templates: &[&str]) -> Result<Self> {
        let mut all: Vec<(String, Vec<String>)> = Vec::new();
        for line in templates {
            let path = subcommand(line.trim_start_matches('!'));
            if all.iter().any(|(p, _)| *p == path) {
                continue;
            }
            let out = Command::new(app)
                .args(path.split_whitespace())
                .arg("--help")
                .output()
                .with_context(|| format!("cannot run planner-app {path} --help"))?;
            let help = String::from_utf8_lossy(&out.stdout);
            let flags: Vec<String> = help
                .lines()
                .filter_map(|l| {
                    let l = l.trim_start();
                    let l = l.strip_prefix("-h, ").unwrap_or(l);
                    let name = l.split([' ', '=', ',', '<']).next()?;
                    (name.starts_with("--") && name != "--help" && name != "--version")
                        .then(|| name.to_owned())
                })
                .collect();
            if !out.status.success() {
                bail!("planner-app {path} --help failed");
            }
            all.push((path, flags));
        }
        Ok(Self(all))
    }

    /// The options of `line`'s subcommand.
    fn of(&self, line: &str) -> &[String] {
        let path = subcommand(line);
        self.0
            .iter()
            .find(|(p, _)| *p == path)
            .map_or(&[], |(_, f)| f.as_slice())
    }
}

/// A command line's subcommand: its first word, and its second when the
/// first is a group (`dataset`, `detector`, `model`, `roadmap`, `robot`,
/// `scene`, `experiment`).
fn subcommand(line: &str) -> String {
    let mut words = line.split_whitespace();
    let first = words.next().unwrap_or_default();
    match first {
        "dataset" | "detector" | "model" | "roadmap" | "robot" | "scene" | "experiment" => {
            format!("{first} {}", words.next().unwrap_or_default())
        }
        _ => first.to_owned(),
    }
}

/// One to three mutations of a command line; an added option is one of
/// the subcommand's `flags` half of the time, else one of [`FLAGS`].
fn mutate(argv: &[String], flags: &[String], rng: &mut Rng) -> Vec<String> {
    let mut argv = argv.to_vec();
    for _ in 0..=rng.below(3) {
        let numbers: Vec<usize> = (0..argv.len())
            .filter(|&j| argv[j].parse::<f64>().is_ok() && !argv[j].contains('{'))
            .collect();
        let paths: Vec<usize> = (0..argv.len()).filter(|&j| argv[j].contains('{')).collect();
        match rng.below(5) {
            0 if !numbers.is_empty() => {
                let j = numbers[rng.below(numbers.len())];
                argv[j] = rng.pick(&NUMBERS).to_owned();
            }
            1 if !paths.is_empty() => {
                let j = paths[rng.below(paths.len())];
                argv[j] = rng.pick(&PATHS).to_owned();
            }
            2 if argv.len() > 2 => {
                let j = 2 + rng.below(argv.len() - 2);
                argv.remove(j);
            }
            3 if argv.len() > 2 => {
                let j = 2 + rng.below(argv.len() - 2);
                let dup = argv[j].clone();
                argv.insert(j, dup);
            }
            _ => {
                let own = !flags.is_empty() && rng.below(2) == 0;
                let flag = if own {
                    flags[rng.below(flags.len())].clone()
                } else {
                    rng.pick(&FLAGS).to_owned()
                };
                argv.push(flag);
                // A number, or now and then a path, for its value.
                let value = if rng.below(4) == 0 {
                    rng.pick(&PATHS)
                } else {
                    rng.pick(&NUMBERS)
                };
                argv.push(value.to_owned());
            }
        }
    }
    argv
}

/// What an unmutated line must do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Expect {
    Success,
    Error,
    Anything,
}

enum Verdict {
    Ok,
    Error(String),
    Timeout,
    Finding(String),
}

/// Runs one command line under `prlimit --as=4G` and a 20 s limit.
fn run_one(app: &Path, work: &Path, argv: &[String]) -> Result<Verdict> {
    let mut cmd = Command::new("prlimit");
    cmd.arg("--as=4294967296")
        .arg("--")
        .arg(app)
        .args(argv)
        .current_dir(work)
        .env("RUST_BACKTRACE", "0")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut child = cmd.spawn().context("cannot start prlimit planner-app")?;
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait()? {
            break Some(status);
        }
        if started.elapsed() > Duration::from_secs(20) {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut log = String::new();
    if let Some(mut err) = child.stderr.take() {
        use std::io::Read;
        let _ = err.read_to_string(&mut log);
    }
    let Some(status) = status else {
        return Ok(Verdict::Timeout);
    };
    let tail = crate::fuzz::last_lines(&log, 20);
    let crashed = log.contains("panicked")
        || log.contains("memory allocation of")
        || log.contains("Insufficient memory")
        || log.contains("can't allocate memory");
    Ok(match status.code() {
        Some(0) if !crashed => Verdict::Ok,
        Some(1 | 2) if !crashed => Verdict::Error(tail),
        _ => Verdict::Finding(format!("status {status}:\n{tail}")),
    })
}

/// The inputs the command lines name.
struct Fixtures {
    ds: PathBuf,
    rm: PathBuf,
    scene: PathBuf,
    path: PathBuf,
    state: PathBuf,
    model: PathBuf,
    detector: PathBuf,
    frame: PathBuf,
    labels: PathBuf,
    kpdg: PathBuf,
}

impl Fixtures {
    fn make(root: &Path, app: &Path, work: &Path) -> Result<Self> {
        let f = Self {
            ds: work.join("ds"),
            rm: work.join("rm.kspr"),
            scene: root.join("fixtures/scenes/rectangle.json"),
            path: work.join("path.json"),
            state: work.join("state.json"),
            model: root.join("fixtures/models/nan.pt"),
            detector: work.join("detector.pt"),
            frame: work.join("frame.png"),
            labels: work.join("labels"),
            kpdg: work.join("kpdg"),
        };
        // The shipped detector, copied: `detector chain` writes beside it.
        for ext in ["pt", "chain.json"] {
            let from = root.join("fixtures/detector/panda-sim").with_extension(ext);
            std::fs::copy(&from, f.detector.with_extension(ext))
                .with_context(|| format!("cannot copy {}", from.display()))?;
        }
        let empty_scene = root.join("fixtures/scenes/empty.json");
        let steps = [
            "dataset collect --small --frames 300 --out {ds}".to_owned(),
            "dataset export {ds} --json {ds}.json".to_owned(),
            "roadmap build --metric image --k 6 --dataset {ds} --out {rm}".to_owned(),
            format!(
                "plan --start 0 --goal 5 --roadmap {{rm}} --scene {} --out {{path}}",
                empty_scene.display()
            ),
            "robot check --save-frame {frame}".to_owned(),
            "detector data --out {labels} --frames 10 --seed 1".to_owned(),
        ];
        for line in steps {
            let step: Vec<String> = split(&line).iter().map(|w| f.fill(w, "")).collect();
            let out = Command::new(app)
                .args(&step)
                .current_dir(work)
                .output()
                .context("cannot start planner-app")?;
            if !out.status.success() {
                bail!(
                    "making the CLI fuzz's fixtures: planner-app {} failed:\n{}",
                    step.join(" "),
                    String::from_utf8_lossy(&out.stderr)
                );
            }
        }
        // The path's first waypoint as a state file (its keypoints array,
        // brackets matched: the file is pretty-printed); an empty file.
        let text = std::fs::read_to_string(&f.path).context("the fixture path")?;
        let start = text
            .find("\"keypoints\"")
            .context("the fixture path has keypoints")?;
        let rest = &text[start..];
        let open = rest.find('[').context("keypoints array")?;
        let mut depth = 0;
        let mut end = open;
        for (k, c) in rest[open..].char_indices() {
            match c {
                '[' => depth += 1,
                ']' => {
                    depth -= 1;
                    if depth == 0 {
                        end = open + k + 1;
                        break;
                    }
                }
                _ => {}
            }
        }
        std::fs::write(&f.state, &rest[open..end]).context("the fixture state")?;
        std::fs::write(work.join("empty"), b"").context("an empty file")?;
        // A KPDataGenerator folder: the frame and its nine keypoints.
        std::fs::create_dir_all(&f.kpdg).context("the KPDG folder")?;
        std::fs::copy(&f.frame, f.kpdg.join("000001.png")).context("the KPDG image")?;
        let points: Vec<String> = (0..9)
            .map(|k| format!("[[{}, {}, 1]]", 100 + 40 * k, 400 - 30 * k))
            .collect();
        std::fs::write(
            f.kpdg.join("000001.json"),
            format!(
                r#"{{"id": 1, "image_rgb": "000001.png", "keypoints": [{}]}}"#,
                points.join(", ")
            ),
        )
        .context("the KPDG keypoints")?;
        Ok(f)
    }

    /// A command-line word with its placeholders filled in.
    fn fill(&self, word: &str, out: &str) -> String {
        let s = |p: &Path| p.display().to_string();
        word.replace("{ds}", &s(&self.ds))
            .replace("{rm}", &s(&self.rm))
            .replace("{scene}", &s(&self.scene))
            .replace("{path}", &s(&self.path))
            .replace("{state}", &s(&self.state))
            .replace("{model}", &s(&self.model))
            .replace("{detector}", &s(&self.detector))
            .replace("{frame}", &s(&self.frame))
            .replace("{labels}", &s(&self.labels))
            .replace("{kpdg}", &s(&self.kpdg))
            .replace("{out}", out)
    }
}
