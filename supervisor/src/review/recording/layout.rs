//! The layout a recording opens with (see `crate::review::blueprint` for how it is logged).

use common::control::LawKind;

use super::entity::*;
use super::{Source, SIM_TIME};
use crate::review::blueprint::{Layout, Node, View, ViewKind};

/// The layout the file opens with. First tab, the run: the paper's figures first
/// (states vs desired, errors, control inputs), the estimates over their true values
/// (all converge to the line 1.0 when the estimates do), beside them for IV.A/IV.B the
/// identifiability monitor's slowest adaptation rate, then V, s, the disturbance,
/// timing, events. Second tab: each raw estimate against its true value, one small plot
/// each (their magnitudes span four decades, so one shared axis shows none of them).
pub fn layout(kind: LawKind, source: Source) -> Layout {
    let ts = |name: &str, contents: &[&str]| Node::View(View::new(ViewKind::TimeSeries, name, contents));
    let (ratio, raw) = if kind == LawKind::SingleInput {
        ("Estimates ĥ/h, α̂ᵢ/αᵢ (1 = truth)", "Estimates ĥ, α̂ᵢ vs truth")
    } else {
        ("Estimates âᵢ/aᵢ (1 = truth)", "Estimates âᵢ vs aᵢ")
    };
    let mut views = vec![
        ts("States vs desired (Fig. 3, 6)", &[STATE, REFERENCE]),
        ts("Tracking error (Fig. 4, 7)", &[ERROR]),
        ts("Control inputs (Fig. 5, 8)", &[TAU]),
        ts(ratio, &[ESTIMATE_RATIO, TRUTH_RATIO]),
    ];
    if matches!(kind, LawKind::MultiInput | LawKind::Robust) {
        views.push(ts("Identifiability: slowest adaptation rate, log₁₀ [1/s]", &[ADAPTATION_RATE]));
    }
    views.extend([
        ts("Lyapunov function V", &[LYAPUNOV]),
        ts("Sliding variable s", &[SLIDING]),
        ts("Disturbance d and ‖d‖₂ vs D", &[DISTURBANCE, DISTURBANCE_NORM, DISTURBANCE_BOUND]),
    ]);
    if matches!(source, Source::Live(_)) {
        views.push(ts("Timing [µs]", &[TIMING]));
        let bars = crate::histograms::NAMES
            .iter()
            .map(|n| Node::View(View::new(ViewKind::BarChart, *n, &[&format!("{HISTOGRAMS}/{n}")])))
            .collect();
        views.push(Node::Tabs(Some("Histograms".into()), bars));
    }
    views.push(Node::View(View::new(ViewKind::TextLog, "Events", &[EVENTS])));
    let names = kind.estimate_names();
    let n = names.len();
    let each = names
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let title = format!("{name} and {} (flat line)", name.replace("hat", ""));
            let view = View::new(ViewKind::TimeSeries, title, &[ESTIMATE, TRUTH])
                .only_series(ESTIMATE, i, n)
                .only_series(TRUTH, i, n)
                .without_legend();
            Node::View(view)
        })
        .collect();
    Layout {
        root: Node::Tabs(None, vec![Node::Grid(Some("Run".into()), 3, views), Node::Grid(Some(raw.into()), 4, each)]),
        timeline: SIM_TIME,
    }
}
