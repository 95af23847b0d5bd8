//! A sweep's figures: AUC_a against the swept parameter, a line per method, a panel per task.

use std::path::{Path, PathBuf};

use super::{param_label, SweepOutcome};
use crate::experiment::figures;

/// One figure per axis, `sweep_<kind>[_<param>]`: AUC_a against the value, a line per method,
/// a panel per task.
pub(super) fn write_figures(dir: &Path, o: &SweepOutcome) -> Vec<String> {
    let mut out = Vec::new();
    for axis in &o.config.axis {
        // A kind swept along one parameter is named by the kind alone.
        let twice = o.config.axis.iter().filter(|a| a.kind == axis.kind).count() > 1;
        let stem: PathBuf = dir.join(if twice {
            format!("sweep_{}_{}", axis.kind.name(), axis.param)
        } else {
            format!("sweep_{}", axis.kind.name())
        });
        let mut panels: Vec<figures::SeverityPanel> = Vec::new();
        for row in o
            .rows
            .iter()
            .filter(|r| r.kind == axis.kind && r.param == axis.param)
        {
            let Some(a) = row.auc_a else { continue };
            let p = match panels.iter().position(|p| p.task == row.task) {
                Some(i) => &mut panels[i],
                None => {
                    panels.push(figures::SeverityPanel {
                        task: row.task.clone(),
                        curves: Vec::new(),
                    });
                    let last = panels.len() - 1;
                    &mut panels[last]
                }
            };
            match p.curves.iter_mut().find(|c| c.0 == row.method) {
                Some(c) => c.1.push((row.value, a.mean)),
                None => p.curves.push((row.method, vec![(row.value, a.mean)])),
            }
        }
        for p in &mut panels {
            for c in &mut p.curves {
                c.1.sort_by(|a, b| a.0.total_cmp(&b.0));
            }
        }
        let title = format!(
            "{}: AUC_a against severity",
            axis.kind.name().replace('_', "-")
        );
        match figures::write_severity(&stem, &title, &param_label(&axis.param), &panels) {
            Ok(files) => out.extend(files.iter().map(|p| p.display().to_string())),
            Err(e) => out.push(format!("error: {e}")),
        }
    }
    out
}
