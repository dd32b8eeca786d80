//! `slurm`: a pipeline as a Slurm job array over a shared cache. Array task `I` runs `automoma
//! run PIPELINE --shard I/N`; a collect job, submitted with `--dependency=afterok` on the array,
//! runs the whole pipeline, which finds every shard's work cached and builds the dataset. A
//! shard that exits non-zero (other than 2, bad input) requeues itself up to `--retries` times;
//! a preempted one is requeued by Slurm (`--requeue`). Either way the cache keeps what it had
//! built, so the re-run builds only what is missing.
//!
//! Everything written into the scripts is checked first: numbers against bounds, `--time` and
//! `--partition` against Slurm's syntax, paths quoted for the shell (and refused in `#SBATCH`
//! lines when Slurm could not read them).

use super::{BadInput, Cli, cache_dir, load};
use crate::plan::MAX_SHARDS;
use anyhow::Context as _;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

#[derive(clap::Args)]
pub(crate) struct SlurmArgs {
    pipeline: PathBuf,
    /// Array tasks, one shard each.
    #[arg(long)]
    shards: u32,
    /// `--cpus-per-task` of every job (the shard's worker threads).
    #[arg(long, default_value_t = 2)]
    cpus_per_task: u32,
    /// `--time` of every job, in Slurm's form (`MM`, `HH:MM:SS`, `D-HH:MM`, ...).
    #[arg(long)]
    time: Option<String>,
    /// `--partition` of every job.
    #[arg(long)]
    partition: Option<String>,
    /// Times a failed shard requeues itself before it counts as failed.
    #[arg(long, default_value_t = 2)]
    retries: u32,
    /// Where the scripts, logs and reports go (default: `slurm/<pipeline name>/` in the project).
    #[arg(long)]
    dir: Option<PathBuf>,
    /// Submit the array and the collect job with `sbatch`.
    #[arg(long)]
    submit: bool,
}

/// The most CPUs a job may ask for, and the most retries.
const MAX_CPUS: u32 = 4096;
const MAX_RETRIES: u32 = 100;

pub(super) fn command(cli: &Cli, a: &SlurmArgs) -> anyhow::Result<ExitCode> {
    let bad = |m: String| anyhow::Error::new(BadInput(m));
    if a.shards == 0 || a.shards > MAX_SHARDS {
        return Err(bad(format!("--shards {}: expected 1 to {MAX_SHARDS}", a.shards)));
    }
    if a.cpus_per_task == 0 || a.cpus_per_task > MAX_CPUS {
        return Err(bad(format!("--cpus-per-task {}: expected 1 to {MAX_CPUS}", a.cpus_per_task)));
    }
    if a.retries > MAX_RETRIES {
        return Err(bad(format!("--retries {}: expected 0 to {MAX_RETRIES}", a.retries)));
    }
    if let Some(t) = &a.time
        && !slurm_time(t)
    {
        return Err(bad(format!("--time `{t}`: expected Slurm's MM, MM:SS, HH:MM:SS, D-HH, D-HH:MM or D-HH:MM:SS")));
    }
    if let Some(p) = &a.partition
        && !(p.len() <= 64 && !p.is_empty() && p.chars().all(|c| c.is_ascii_alphanumeric() || "_-.,".contains(c)))
    {
        return Err(bad(format!("--partition `{p}`: expected letters, digits, `_`, `-`, `.` or `,`")));
    }
    let (spec, _) = load(&a.pipeline)?;
    let abs = |p: &Path| std::path::absolute(p).with_context(|| format!("resolving {}", p.display()));
    let paths = Paths {
        exe: std::env::current_exe().context("finding the automoma executable")?,
        pipeline: abs(&a.pipeline)?,
        cache: abs(&cache_dir(&cli.cache, Some(&spec)))?,
        dir: abs(&a.dir.clone().unwrap_or_else(|| spec.project_root.join("slurm").join(&spec.name)))?,
    };
    if paths.dir.to_str().is_none_or(|s| s.chars().any(|c| c.is_whitespace() || "%'\"\\$`".contains(c))) {
        return Err(bad(format!(
            "{}: a folder for Slurm's `#SBATCH --output` must not hold spaces, quotes, `%`, `$` or `\\`",
            paths.dir.display()
        )));
    }
    let backend = cli.backend.map(|b| match b {
        super::BackendArg::Cpu => "cpu",
        super::BackendArg::Gpu => "gpu",
        super::BackendArg::Auto => "auto",
    });
    let scripts = Scripts { a, paths: &paths, name: &spec.name, backend };
    for sub in ["logs", "reports"] {
        let d = paths.dir.join(sub);
        std::fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
    }
    let shards = paths.dir.join("shards.sbatch");
    let collect = paths.dir.join("collect.sbatch");
    write_script(&shards, &scripts.shards())?;
    write_script(&collect, &scripts.collect())?;
    eprintln!("wrote {} and {}", shards.display(), collect.display());
    if !a.submit {
        eprintln!(
            "submit with: sbatch --parsable {} then sbatch --dependency=afterok:<array job id> {}",
            shards.display(),
            collect.display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    let array = sbatch(&[shards.as_os_str()])?;
    let dependency = format!("--dependency=afterok:{array}");
    let collect_id = sbatch(&[dependency.as_ref(), "--kill-on-invalid-dep=yes".as_ref(), collect.as_os_str()])?;
    println!("array_job={array}");
    println!("collect_job={collect_id}");
    eprintln!("{}: array job {array} ({} shards), collect job {collect_id} after it", spec.name, a.shards);
    Ok(ExitCode::SUCCESS)
}

/// Absolute paths the scripts name.
struct Paths {
    exe: PathBuf,
    pipeline: PathBuf,
    cache: PathBuf,
    dir: PathBuf,
}

struct Scripts<'a> {
    a: &'a SlurmArgs,
    paths: &'a Paths,
    name: &'a str,
    backend: Option<&'static str>,
}

impl Scripts<'_> {
    /// The `#SBATCH` lines every job shares, then `job`'s own.
    fn header(&self, job: &str, extra: &[String]) -> String {
        let mut s = String::from("#!/bin/bash\n");
        s.push_str(&format!("# Written by `automoma slurm` for pipeline `{}`: {job}.\n", self.name));
        s.push_str(&format!("#SBATCH --job-name=automoma-{}\n", job_name(self.name)));
        s.push_str(&format!("#SBATCH --cpus-per-task={}\n", self.a.cpus_per_task));
        if let Some(t) = &self.a.time {
            s.push_str(&format!("#SBATCH --time={t}\n"));
        }
        if let Some(p) = &self.a.partition {
            s.push_str(&format!("#SBATCH --partition={p}\n"));
        }
        for e in extra {
            s.push_str(&format!("#SBATCH {e}\n"));
        }
        s.push_str("set -u\n");
        s
    }

    /// `automoma [--backend B] --quiet --cache CACHE run PIPELINE --jobs J`, quoted.
    fn run_line(&self) -> String {
        let p = self.paths;
        let backend = self.backend.map(|b| format!(" --backend {b}")).unwrap_or_default();
        format!(
            "{}{backend} --quiet --cache {} run {} --jobs \"${{SLURM_CPUS_PER_TASK:-{}}}\"",
            quote(&p.exe),
            quote(&p.cache),
            quote(&p.pipeline),
            self.a.cpus_per_task
        )
    }

    fn shards(&self) -> String {
        let (n, dir, r) = (self.a.shards, self.paths.dir.display(), self.a.retries);
        let mut s = self.header(
            "one shard per array task",
            &[
                format!("--array=1-{n}"),
                "--requeue".into(),
                "--open-mode=append".into(),
                format!("--output={dir}/logs/shard-%a.log"),
            ],
        );
        s.push_str(&format!(
            "status=0\n{} --shard \"${{SLURM_ARRAY_TASK_ID}}/{n}\" --report {}/reports/shard-\"${{SLURM_ARRAY_TASK_ID}}\".json || status=$?\n",
            self.run_line(),
            quote(&self.paths.dir)
        ));
        s.push_str(&format!(
            "# Exit 2 is bad input: no retry helps. Anything else re-runs what the cache lacks.\n\
             if [ \"$status\" -ne 0 ] && [ \"$status\" -ne 2 ] && [ \"${{SLURM_RESTART_COUNT:-0}}\" -lt {r} ]; then\n\
             \x20 echo \"shard ${{SLURM_ARRAY_TASK_ID}}/{n} exited $status; requeued (restart ${{SLURM_RESTART_COUNT:-0}} of {r})\" >&2\n\
             \x20 scontrol requeue \"${{SLURM_ARRAY_JOB_ID}}_${{SLURM_ARRAY_TASK_ID}}\"\n\
             fi\n\
             exit \"$status\"\n"
        ));
        s
    }

    fn collect(&self) -> String {
        let dir = self.paths.dir.display();
        let mut s = self.header("the collect job (the dataset)", &[format!("--output={dir}/logs/collect.log")]);
        s.push_str(&format!("exec {} --report {}/reports/collect.json\n", self.run_line(), quote(&self.paths.dir)));
        s
    }
}

/// A job name Slurm and a shell take as it is.
fn job_name(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect()
}

/// `p` in single quotes for bash.
fn quote(p: &Path) -> String {
    format!("'{}'", p.to_string_lossy().replace('\'', r"'\''"))
}

/// Whether `t` is one of Slurm's `--time` forms.
fn slurm_time(t: &str) -> bool {
    let nums = |s: &str, most: usize| {
        let parts: Vec<&str> = s.split(':').collect();
        parts.len() <= most
            && parts.iter().all(|p| !p.is_empty() && p.len() <= 6 && p.bytes().all(|b| b.is_ascii_digit()))
    };
    match t.split_once('-') {
        Some((days, rest)) => nums(days, 1) && nums(rest, 3),
        None => nums(t, 3),
    }
}

fn write_script(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755))
            .with_context(|| format!("making {} executable", path.display()))?;
    }
    Ok(())
}

/// Runs `sbatch --parsable ARGS` and returns the job id it prints.
fn sbatch(args: &[&std::ffi::OsStr]) -> anyhow::Result<String> {
    let out = Command::new("sbatch")
        .arg("--parsable")
        .args(args)
        .output()
        .context("running sbatch (is Slurm installed and on PATH?)")?;
    if !out.status.success() {
        anyhow::bail!("sbatch {:?} failed: {}", args, String::from_utf8_lossy(&out.stderr).trim());
    }
    let text = String::from_utf8_lossy(&out.stdout);
    // `--parsable` prints `jobid[;cluster]`.
    let id = text.trim().split(';').next().unwrap_or("").to_string();
    if id.is_empty() || !id.bytes().all(|b| b.is_ascii_digit()) {
        anyhow::bail!("sbatch printed `{}`, not a job id", text.trim());
    }
    Ok(id)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slurm_times_are_checked() {
        for ok in ["30", "30:00", "1:00:00", "2-0", "2-12:30", "2-12:30:00"] {
            assert!(slurm_time(ok), "{ok}");
        }
        for bad in ["", "1h", "1:00:00:00", "-1", "1-", "$(rm)", "1 ; x", "1:2:3-4"] {
            assert!(!slurm_time(bad), "{bad}");
        }
    }

    #[test]
    fn paths_are_quoted_for_the_shell() {
        assert_eq!(quote(Path::new("/a b/it's")), r"'/a b/it'\''s'");
        assert_eq!(job_name("demo v2/x"), "demo_v2_x");
    }
}
