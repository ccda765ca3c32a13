//! The paper's Table 1 (task-completion accuracy, %, real robot) as data, and a markdown
//! view that prints this project's measured cells next to it, so docs can compare them.
//! "—" in the paper (ACT and PACT without TE at dims 32 and 64) means "unstable, not run".

use super::table::{task_order, task_title, Arch, TableCell, VARIANTS};

/// Dims of the paper's table.
pub const PAPER_DIMS: [usize; 5] = [32, 64, 128, 256, 512];

/// Per task, per dim (rows of [`PAPER_DIMS`]), the columns ACT, ACT+TE, PACT, PACT+TE.
pub const PAPER_TABLE1: [(&str, [[Option<f64>; 4]; 5]); 3] = [
    (
        "feeding",
        [
            [None, Some(67.2), None, Some(76.1)],
            [None, Some(72.1), None, Some(85.2)],
            [Some(54.8), Some(73.1), Some(73.1), Some(90.8)],
            [Some(66.4), Some(87.6), Some(69.1), Some(87.1)],
            [Some(68.4), Some(76.5), Some(69.7), Some(88.1)],
        ],
    ),
    (
        "wiping",
        [
            [None, Some(59.6), None, Some(75.9)],
            [None, Some(88.1), None, Some(96.3)],
            [Some(97.5), Some(91.2), Some(98.3), Some(100.0)],
            [Some(97.6), Some(99.8), Some(98.9), Some(99.6)],
            [Some(99.0), Some(100.0), Some(99.8), Some(100.0)],
        ],
    ),
    (
        "fetching",
        [
            [None, Some(9.9), None, Some(63.2)],
            [None, Some(16.6), None, Some(70.0)],
            [Some(50.0), Some(63.2), Some(73.3), Some(73.3)],
            [Some(69.9), Some(76.6), Some(83.3), Some(80.0)],
            [Some(79.9), Some(86.6), Some(93.3), Some(100.0)],
        ],
    ),
];

/// The paper's accuracy (%) for a cell, `None` where it reports none (or for unknown input).
pub fn paper_accuracy(task: &str, arch: Arch, te: bool, dim: usize) -> Option<f64> {
    let row = PAPER_DIMS.iter().position(|d| *d == dim)?;
    let col = VARIANTS.iter().position(|v| *v == (arch, te))?;
    let (_, rows) = PAPER_TABLE1
        .iter()
        .find(|(t, _)| t.eq_ignore_ascii_case(task))?;
    rows[row][col]
}

/// Per task a table with, for each column, "ours" (rate % [Wilson 95 %]) and the paper's
/// number side by side; rows are the union of the paper's dims and the measured ones.
pub fn render_comparison_md(cells: &[TableCell], tasks: &[&str]) -> String {
    let mut out = String::new();
    for task in task_order(cells, tasks) {
        out.push_str(&format!(
            "### {} — this run vs the paper's Table 1\n\n",
            task_title(&task)
        ));
        out.push_str("| Dim |");
        for (a, te) in VARIANTS {
            out.push_str(&format!(
                " {} (ours) | {} (paper) |",
                a.label(te),
                a.label(te)
            ));
        }
        out.push_str("\n|---:|");
        out.push_str(&"---:|".repeat(VARIANTS.len() * 2));
        out.push('\n');
        let mut dims: Vec<usize> = PAPER_DIMS.to_vec();
        dims.extend(cells.iter().filter(|c| c.task == task).map(|c| c.dim));
        dims.sort_unstable();
        dims.dedup();
        for dim in dims {
            out.push_str(&format!("| {dim} |"));
            for (a, te) in VARIANTS {
                let ours = cells
                    .iter()
                    .find(|c| {
                        c.task == task && c.arch == a && c.te == te && c.dim == dim && c.trials > 0
                    })
                    .map_or_else(|| "—".to_string(), |c| c.display());
                let paper = paper_accuracy(&task, a, te, dim)
                    .map_or_else(|| "—".to_string(), |v| format!("{v:.1}"));
                out.push_str(&format!(" {ours} | {paper} |"));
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

    #[test]
    fn paper_values_are_the_published_ones() {
        assert_eq!(paper_accuracy("feeding", Arch::Pact, true, 32), Some(76.1));
        assert_eq!(paper_accuracy("Fetching", Arch::Act, true, 32), Some(9.9));
        assert_eq!(paper_accuracy("wiping", Arch::Act, true, 256), Some(99.8));
        assert_eq!(
            paper_accuracy("fetching", Arch::Pact, false, 256),
            Some(83.3)
        );
        assert_eq!(paper_accuracy("feeding", Arch::Act, false, 64), None);
        assert_eq!(paper_accuracy("feeding", Arch::Act, false, 48), None);
        assert_eq!(paper_accuracy("stacking", Arch::Act, true, 32), None);
    }

    #[test]
    fn comparison_puts_ours_next_to_the_paper() {
        let cells = vec![TableCell::new(
            "feeding",
            Arch::Pact,
            32,
            true,
            10,
            8,
            2000,
            1,
        )];
        let md = render_comparison_md(&cells, &["feeding"]);
        let lines: Vec<&str> = md.lines().collect();
        assert_eq!(lines[0], "### Feeding — this run vs the paper's Table 1");
        assert_eq!(
            lines[2],
            "| Dim | ACT (ours) | ACT (paper) | ACT+TE (ours) | ACT+TE (paper) | PACT (ours) | PACT (paper) | PACT+TE (ours) | PACT+TE (paper) |"
        );
        assert_eq!(
            lines[4],
            "| 32 | — | — | — | 67.2 | — | — | 80 % [49–94] | 76.1 |"
        );
        assert_eq!(
            lines[8],
            "| 512 | — | 68.4 | — | 76.5 | — | 69.7 | — | 88.1 |"
        );
    }
}
