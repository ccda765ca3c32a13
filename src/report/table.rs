//! The results table: one [`TableCell`] per (task, arch, dim, TE) exactly as `results.json`
//! stores it, Wilson 95 % intervals (from [`crate::control::scoring`]), and `table.md` in the
//! paper's layout (per task: rows = dims, columns ACT, ACT+TE, PACT, PACT+TE).

use std::collections::BTreeSet;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::ReportError;
use crate::stats::wilson_95;

/// The two architectures of the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Arch {
    Act,
    Pact,
}

impl Arch {
    pub fn as_str(self) -> &'static str {
        match self {
            Arch::Act => "act",
            Arch::Pact => "pact",
        }
    }
    pub fn parse(s: &str) -> Option<Arch> {
        match s.to_ascii_lowercase().as_str() {
            "act" => Some(Arch::Act),
            "pact" => Some(Arch::Pact),
            _ => None,
        }
    }
    /// The column title, with `+TE` when temporal ensembling is on.
    pub fn label(self, te: bool) -> &'static str {
        match (self, te) {
            (Arch::Act, false) => "ACT",
            (Arch::Act, true) => "ACT+TE",
            (Arch::Pact, false) => "PACT",
            (Arch::Pact, true) => "PACT+TE",
        }
    }
}

impl std::fmt::Display for Arch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The four columns of the paper's table, in its order.
pub const VARIANTS: [(Arch, bool); 4] = [
    (Arch::Act, false),
    (Arch::Act, true),
    (Arch::Pact, false),
    (Arch::Pact, true),
];

/// One evaluated cell, field for field the object in `results.json`:
/// `{"task","arch","dim","te","trials","successes","rate","ci95":[lo,hi],"train_steps","seed"}`.
/// `rate` and `ci95` are fractions in [0, 1]; `seed` is the training seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableCell {
    pub task: String,
    pub arch: Arch,
    pub dim: usize,
    pub te: bool,
    pub trials: usize,
    pub successes: usize,
    pub rate: f64,
    pub ci95: [f64; 2],
    pub train_steps: usize,
    pub seed: u64,
}

impl TableCell {
    /// A cell from counts; `rate` and the Wilson interval are derived.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        task: impl Into<String>,
        arch: Arch,
        dim: usize,
        te: bool,
        trials: usize,
        successes: usize,
        train_steps: usize,
        seed: u64,
    ) -> Self {
        let successes = successes.min(trials);
        let rate = if trials == 0 {
            0.0
        } else {
            successes as f64 / trials as f64
        };
        let (lo, hi) = wilson_95(successes, trials);
        TableCell {
            task: task.into(),
            arch,
            dim,
            te,
            trials,
            successes,
            rate,
            ci95: [lo, hi],
            train_steps,
            seed,
        }
    }

    /// "rate % [lo–hi]" with whole percents, e.g. `76 % [62–86]`.
    pub fn display(&self) -> String {
        format!(
            "{:.0} % [{:.0}–{:.0}]",
            self.rate * 100.0,
            self.ci95[0] * 100.0,
            self.ci95[1] * 100.0
        )
    }

    fn key(&self) -> (&str, Arch, usize, bool) {
        (&self.task, self.arch, self.dim, self.te)
    }
}

/// Sort cells by (task, arch, dim, te) — the order `results.json` is written in.
pub fn sort_cells(cells: &mut [TableCell]) {
    cells.sort_by(|a, b| a.key().cmp(&b.key()));
}

/// Write `results.json` (a pretty-printed list, sorted) atomically (temp file + rename).
pub fn write_results_json(path: &Path, cells: &[TableCell]) -> Result<(), ReportError> {
    let mut sorted = cells.to_vec();
    sort_cells(&mut sorted);
    let text = serde_json::to_string_pretty(&sorted)
        .map_err(|e| ReportError::input(path, e.to_string()))?;
    write_atomic(path, format!("{text}\n").as_bytes())
}

/// Read a `results.json` written by [`write_results_json`].
pub fn read_results_json(path: &Path) -> Result<Vec<TableCell>, ReportError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| {
        ReportError::input(
            path,
            format!("{e}; expected a list of {{task, arch, dim, te, trials, successes, rate, ci95, train_steps, seed}}"),
        )
    })
}

/// Write bytes to `path` via a sibling temp file and a rename, creating the directory.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ReportError> {
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| ReportError::Io { path: p, source }
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// Capitalised task name for headings ("fetching" → "Fetching").
pub fn task_title(task: &str) -> String {
    let mut c = task.chars();
    match c.next() {
        Some(f) => f.to_uppercase().collect::<String>() + c.as_str(),
        None => String::new(),
    }
}

/// The tasks in `order` first, then any other task present in `cells`.
pub fn task_order(cells: &[TableCell], order: &[&str]) -> Vec<String> {
    let mut tasks: Vec<String> = order.iter().map(|t| t.to_string()).collect();
    for c in cells {
        if !tasks.contains(&c.task) {
            tasks.push(c.task.clone());
        }
    }
    tasks
}

/// `table.md` in the paper's layout: a section per task, rows = dims (ascending), columns
/// ACT, ACT+TE, PACT, PACT+TE, cells "rate % [lo–hi]" (Wilson 95 %), `—` where nothing was
/// evaluated, the best rate of a row in bold (as in the paper). Tasks with no cell are left out.
pub fn render_table_md(cells: &[TableCell], tasks: &[&str]) -> String {
    let mut out = String::new();
    for task in task_order(cells, tasks) {
        let of_task: Vec<&TableCell> = cells.iter().filter(|c| c.task == task).collect();
        if of_task.is_empty() {
            continue;
        }
        let trials: BTreeSet<usize> = of_task.iter().map(|c| c.trials).collect();
        let n = trials
            .iter()
            .map(|t| t.to_string())
            .collect::<Vec<_>>()
            .join("/");
        out.push_str(&format!(
            "### {} (success %, Wilson 95 % interval, n = {n} trials per cell)\n\n",
            task_title(&task)
        ));
        out.push_str("| Dim | ACT | ACT+TE | PACT | PACT+TE |\n|---:|---:|---:|---:|---:|\n");
        let dims: BTreeSet<usize> = of_task.iter().map(|c| c.dim).collect();
        for dim in dims {
            let row: Vec<Option<&TableCell>> = VARIANTS
                .iter()
                .map(|(a, te)| {
                    of_task
                        .iter()
                        .copied()
                        .find(|c| c.arch == *a && c.te == *te && c.dim == dim)
                })
                .collect();
            let best = row
                .iter()
                .flatten()
                .filter(|c| c.trials > 0)
                .map(|c| c.rate)
                .fold(f64::NEG_INFINITY, f64::max);
            out.push_str(&format!("| {dim} |"));
            for cell in row {
                match cell {
                    Some(c) if c.trials > 0 && c.rate == best => {
                        out.push_str(&format!(" **{}** |", c.display()))
                    }
                    Some(c) if c.trials > 0 => out.push_str(&format!(" {} |", c.display())),
                    _ => out.push_str(" — |"),
                }
            }
            out.push('\n');
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(arch: Arch, dim: usize, te: bool, s: usize, n: usize) -> TableCell {
        TableCell::new("feeding", arch, dim, te, n, s, 3000, 7)
    }

    #[test]
    fn cells_serialise_to_exactly_the_issue_h_schema() {
        let c = cell(Arch::Pact, 32, true, 8, 10);
        let v = serde_json::to_value(&c).unwrap();
        let keys: Vec<&str> = v.as_object().unwrap().keys().map(|k| k.as_str()).collect();
        assert_eq!(
            keys,
            [
                "task",
                "arch",
                "dim",
                "te",
                "trials",
                "successes",
                "rate",
                "ci95",
                "train_steps",
                "seed"
            ]
        );
        assert_eq!(v["arch"], "pact");
        assert_eq!(v["te"], true);
        assert_eq!(v["rate"], 0.8);
        // Wilson 95 % for 8/10 (statsmodels proportion_confint(..., method="wilson")).
        assert!((c.ci95[0] - 0.4902).abs() < 1e-4 && (c.ci95[1] - 0.9433).abs() < 1e-4);
        let back: TableCell = serde_json::from_value(v).unwrap();
        assert_eq!(back, c);
        assert!(serde_json::from_str::<TableCell>(
            &serde_json::to_string(&c).unwrap().replace("pact", "xact")
        )
        .is_err());
    }

    #[test]
    fn wilson_intervals_at_the_edges() {
        // 50/50: statsmodels gives (0.9287, 1.0); 0/50: (0.0, 0.0713).
        let all = cell(Arch::Act, 64, false, 50, 50);
        assert!((all.ci95[0] - 0.92865).abs() < 1e-4 && all.ci95[1] == 1.0);
        let none = cell(Arch::Act, 64, false, 0, 50);
        assert!(none.ci95[0].abs() < 1e-12 && (none.ci95[1] - 0.07135).abs() < 1e-4);
        // Successes above trials are clamped, zero trials give the vacuous interval.
        assert_eq!(cell(Arch::Act, 64, false, 9, 5).successes, 5);
        assert_eq!(cell(Arch::Act, 64, false, 0, 0).ci95, [0.0, 1.0]);
        assert_eq!(all.display(), "100 % [93–100]");
    }

    #[test]
    fn table_md_has_the_paper_layout() {
        let cells = vec![
            cell(Arch::Pact, 128, true, 10, 10),
            cell(Arch::Act, 32, true, 5, 10),
            cell(Arch::Pact, 32, true, 8, 10),
            cell(Arch::Act, 32, false, 0, 10),
            TableCell::new("wiping", Arch::Act, 32, false, 10, 3, 3000, 7),
        ];
        let md = render_table_md(&cells, &["feeding", "wiping", "fetching"]);
        let expected = "\
### Feeding (success %, Wilson 95 % interval, n = 10 trials per cell)

| Dim | ACT | ACT+TE | PACT | PACT+TE |
|---:|---:|---:|---:|---:|
| 32 | 0 % [0–28] | 50 % [24–76] | — | **80 % [49–94]** |
| 128 | — | — | — | **100 % [72–100]** |

### Wiping (success %, Wilson 95 % interval, n = 10 trials per cell)

| Dim | ACT | ACT+TE | PACT | PACT+TE |
|---:|---:|---:|---:|---:|
| 32 | **30 % [11–60]** | — | — | — |

";
        assert_eq!(md, expected);
    }

    #[test]
    fn results_json_round_trips_sorted_and_bad_files_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out/results.json");
        let cells = vec![
            cell(Arch::Pact, 64, true, 3, 4),
            cell(Arch::Act, 512, false, 1, 4),
            cell(Arch::Act, 64, true, 2, 4),
        ];
        write_results_json(&p, &cells).unwrap();
        let back = read_results_json(&p).unwrap();
        assert_eq!(
            back.iter().map(|c| (c.arch, c.dim)).collect::<Vec<_>>(),
            [(Arch::Act, 64), (Arch::Act, 512), (Arch::Pact, 64)]
        );
        std::fs::write(&p, "{\"task\": 1}").unwrap();
        let msg = read_results_json(&p).unwrap_err().to_string();
        assert!(
            msg.contains("results.json") && msg.contains("expected a list"),
            "{msg}"
        );
    }
}
