//! Scoring: per-(task, arch, dim, TE) tallies as [`ResultCell`]s (their intervals from
//! [`crate::stats`]), and the accuracy table in the paper's layout (one row per embedding dim,
//! per task the columns ACT, ACT+TE, PACT, PACT+TE; cells are success rates in percent).
//! Every trial counts in `n`: an intervention (e-stop) or an aborted trial is a trial that did
//! not succeed, so it lowers the rate and widens nothing; they are also counted apart.

use std::collections::BTreeSet;

use super::snapshot::{ResultCell, TrialOutcome};
use crate::stats::wilson_95;

impl ResultCell {
    /// Success rate in [0, 1] (partials do not count as successes).
    pub fn rate(&self) -> f64 {
        if self.trials == 0 {
            0.0
        } else {
            self.successes as f64 / self.trials as f64
        }
    }
    pub fn ci95(&self) -> (f64, f64) {
        wilson_95(self.successes, self.trials)
    }
}

/// One scored trial reduced to what the table needs.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoredTrial {
    pub task: String,
    pub arch: String,
    pub dim: usize,
    pub te: bool,
    pub outcome: TrialOutcome,
    /// The operator aborted it (a failure).
    pub aborted: bool,
}

/// Tally trials into cells, sorted by (task, arch, dim, te).
pub fn tally(trials: &[ScoredTrial]) -> Vec<ResultCell> {
    let mut cells: Vec<ResultCell> = Vec::new();
    for t in trials {
        let idx = cells
            .iter()
            .position(|c| c.task == t.task && c.arch == t.arch && c.dim == t.dim && c.te == t.te);
        let cell = match idx {
            Some(i) => &mut cells[i],
            None => {
                cells.push(ResultCell {
                    task: t.task.clone(),
                    arch: t.arch.clone(),
                    dim: t.dim,
                    te: t.te,
                    ..ResultCell::default()
                });
                let last = cells.len() - 1;
                &mut cells[last]
            }
        };
        cell.trials += 1;
        match t.outcome {
            TrialOutcome::Success => cell.successes += 1,
            TrialOutcome::Partial => cell.partials += 1,
            TrialOutcome::Intervention => cell.interventions += 1,
            TrialOutcome::Fail => {}
        }
        if t.aborted {
            cell.aborted += 1;
        }
    }
    cells.sort_by(|a, b| (&a.task, &a.arch, a.dim, a.te).cmp(&(&b.task, &b.arch, b.dim, b.te)));
    cells
}

/// The four column variants of the paper's table, in order.
const VARIANTS: [(&str, bool, &str); 4] = [
    ("act", false, "ACT"),
    ("act", true, "ACT+TE"),
    ("pact", false, "PACT"),
    ("pact", true, "PACT+TE"),
];

/// Render the accuracy table as markdown: rows are dims, per task four columns. Cells are
/// `rate %` with the trial count (`76.1 (n=30)`); `—` where nothing was scored. The best cell
/// of each (task, dim) row group is bold, as in the paper. `tasks` fixes the column order;
/// tasks present in `cells` but not listed are appended.
pub fn render_accuracy_table(cells: &[ResultCell], tasks: &[&str]) -> String {
    let mut task_list: Vec<String> = tasks.iter().map(|t| t.to_string()).collect();
    for c in cells {
        if !task_list.contains(&c.task) {
            task_list.push(c.task.clone());
        }
    }
    let dims: BTreeSet<usize> = cells.iter().map(|c| c.dim).collect();
    let mut out = String::new();
    out.push_str("| Dim |");
    for t in &task_list {
        for (_, _, label) in VARIANTS {
            out.push_str(&format!(" {} {label} |", capitalise(t)));
        }
    }
    out.push('\n');
    out.push_str("|---:|");
    for _ in 0..task_list.len() * VARIANTS.len() {
        out.push_str("---:|");
    }
    out.push('\n');
    for dim in dims {
        out.push_str(&format!("| {dim} |"));
        for t in &task_list {
            let group: Vec<Option<&ResultCell>> = VARIANTS
                .iter()
                .map(|(arch, te, _)| {
                    cells.iter().find(|c| {
                        &c.task == t
                            && c.arch.eq_ignore_ascii_case(arch)
                            && c.te == *te
                            && c.dim == dim
                    })
                })
                .collect();
            let best = group
                .iter()
                .flatten()
                .filter(|c| c.trials > 0)
                .map(|c| c.rate())
                .fold(None, |m: Option<f64>, r| Some(m.map_or(r, |m| m.max(r))));
            for cell in group {
                match cell {
                    Some(c) if c.trials > 0 => {
                        let text = format!("{:.1} (n={})", c.rate() * 100.0, c.trials);
                        if Some(c.rate()) == best {
                            out.push_str(&format!(" **{text}** |"));
                        } else {
                            out.push_str(&format!(" {text} |"));
                        }
                    }
                    _ => out.push_str(" — |"),
                }
            }
        }
        out.push('\n');
    }
    out
}

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    match c.next() {
        Some(f) => f.to_uppercase().collect::<String>() + c.as_str(),
        None => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(arch: &str, dim: usize, te: bool, outcome: TrialOutcome) -> ScoredTrial {
        ScoredTrial {
            task: "feeding".into(),
            arch: arch.into(),
            dim,
            te,
            outcome,
            aborted: false,
        }
    }

    #[test]
    fn tally_groups_by_task_arch_dim_and_te() {
        use TrialOutcome::*;
        let cells = tally(&[
            trial("pact", 64, true, Success),
            trial("pact", 64, true, Partial),
            trial("pact", 64, true, Success),
            trial("act", 64, true, Fail),
        ]);
        assert_eq!(cells.len(), 2);
        assert_eq!(cells[1].arch, "pact");
        assert_eq!(
            (cells[1].trials, cells[1].successes, cells[1].partials),
            (3, 2, 1)
        );
        assert_eq!(cells[0].successes, 0);
    }

    #[test]
    fn interventions_are_trials_that_did_not_succeed() {
        use TrialOutcome::*;
        let mut aborted = trial("pact", 64, true, Fail);
        aborted.aborted = true;
        let cells = tally(&[
            trial("pact", 64, true, Success),
            trial("pact", 64, true, Intervention),
            aborted,
            trial("pact", 64, true, Success),
        ]);
        let c = &cells[0];
        assert_eq!(
            (c.trials, c.successes, c.interventions, c.aborted),
            (4, 2, 1, 1)
        );
        assert_eq!(c.rate(), 0.5);
        assert_eq!(c.ci95(), wilson_95(2, 4));
    }

    #[test]
    fn accuracy_table_has_the_paper_layout() {
        use TrialOutcome::*;
        let mut trials = vec![
            trial("act", 32, true, Success),
            trial("act", 32, true, Fail),
        ];
        trials.push(trial("pact", 32, true, Success));
        trials.push(trial("pact", 128, false, Fail));
        let md = render_accuracy_table(&tally(&trials), &["feeding", "wiping"]);
        let lines: Vec<&str> = md.lines().collect();
        assert_eq!(
            lines[0],
            "| Dim | Feeding ACT | Feeding ACT+TE | Feeding PACT | Feeding PACT+TE | Wiping ACT | Wiping ACT+TE | Wiping PACT | Wiping PACT+TE |"
        );
        assert_eq!(
            lines[2],
            "| 32 | — | 50.0 (n=2) | — | **100.0 (n=1)** | — | — | — | — |"
        );
        assert_eq!(
            lines[3],
            "| 128 | — | — | **0.0 (n=1)** | — | — | — | — | — |"
        );
        assert_eq!(lines.len(), 4);
    }
}
