//! The layout a recording opens with (see `crate::review::blueprint` for how it is logged).
//!
//! Tabs of plots stacked on a shared time range, as a control engineer reads a run: first the paper's figures (states vs desired, errors, control inputs), then the
//! adaptation (the estimates over their true values, which all reach the line 1.0 when
//! they converge; the identifiability monitor's slowest rate for IV.A/IV.B; V), then
//! the sliding variable and the disturbance, then for a live run its timing (per tick,
//! the percentile plot of every histogram, the events), last each raw estimate against
//! its true value, one small plot each (their magnitudes span four decades, so one
//! shared axis shows none of them). Every tab is filled: no empty cell at the README's
//! window size.

use common::config::Experiment;
use common::control::LawKind;

use super::entity::*;
use super::{Source, SIM_TIME};
use crate::review::blueprint::{Layout, Node, View, ViewKind};

/// A time-series view of `entities`, its legend the names of their series.
fn plot(kind: LawKind, title: &str, entities: &[&str]) -> Node {
    let names: Vec<String> = entities.iter().flat_map(|e| style(kind, e).names).collect();
    Node::View(View::new(ViewKind::TimeSeries, title, entities).legend(&names))
}

fn column(name: &str, children: Vec<Node>) -> Node {
    Node::Column(Some(name.into()), children)
}

/// The adaptation tab: the ratio plots, then V (beside the identifiability monitor's
/// slowest rate for the laws it applies to).
fn adaptation(kind: LawKind) -> Node {
    let groups = ratio_groups(kind);
    let entities: Vec<String> = (0..groups.len()).map(ratio_entity).collect();
    let mut views: Vec<Node> = groups
        .iter()
        .zip(&entities)
        .map(|(range, entity)| {
            let title = if kind == LawKind::SingleInput {
                "Estimates ĥ/h, α̂ᵢ/αᵢ (1 = truth)".to_string()
            } else {
                format!("Estimates âᵢ/aᵢ, i = {}–{} (1 = truth)", range.start + 1, range.end)
            };
            plot(kind, &title, &[entity.as_str(), TRUTH_RATIO])
        })
        .collect();
    let lyapunov = plot(kind, "Lyapunov function V", &[LYAPUNOV]);
    views.push(if matches!(kind, LawKind::MultiInput | LawKind::Robust) {
        let rate = plot(kind, "Identifiability: slowest adaptation rate, log₁₀ [1/s] per 5 s", &[ADAPTATION_RATE]);
        Node::Row(None, vec![rate, lyapunov])
    } else {
        lyapunov
    });
    column("Adaptation", views)
}

/// The per-estimate tab: each estimate and its true value, two plots to a row.
fn each_estimate(kind: LawKind) -> Node {
    let names = kind.estimate_names();
    let n = names.len();
    let views = names
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let title = format!("{name} and {} (flat line)", name.replace("hat", ""));
            let view = View::new(ViewKind::TimeSeries, title, &[ESTIMATE, TRUTH])
                .only_series(ESTIMATE, i, n)
                .only_series(TRUTH, i, n);
            Node::View(view)
        })
        .collect();
    let title = if kind == LawKind::SingleInput { "Estimates ĥ, α̂ᵢ vs truth" } else { "Estimates âᵢ vs aᵢ" };
    Node::Grid(Some(title.into()), 2, views)
}

/// The layout the file opens with.
pub fn layout(exp: &Experiment, source: Source) -> Layout {
    let kind = exp.controller;
    let tracking = column(
        "Tracking",
        vec![
            plot(kind, "States vs desired (Fig. 3, 6)", &[STATE, REFERENCE]),
            plot(kind, "Tracking error (Fig. 4, 7)", &[ERROR]),
            plot(kind, "Control inputs (Fig. 5, 8)", &[TAU]),
        ],
    );
    let events = Node::View(View::new(ViewKind::TextLog, "Events", &[EVENTS]));
    let mut sliding = vec![
        plot(kind, "Sliding variable s", &[SLIDING]),
        plot(kind, "Disturbance d and ‖d‖₂ vs D", &[DISTURBANCE, DISTURBANCE_NORM, DISTURBANCE_BOUND]),
    ];
    let mut tabs = vec![tracking, adaptation(kind)];
    if matches!(source, Source::Live(_)) {
        tabs.push(column("Sliding variable, disturbance", sliding));
        let percentiles = Node::View(View::new(ViewKind::Spatial2D, "Latency percentiles", &[PERCENTILES]));
        tabs.push(column(
            "Timing",
            vec![plot(kind, "Timing per tick [µs]", &[TIMING]), Node::Row(None, vec![percentiles, events])],
        ));
    } else {
        sliding.push(events);
        tabs.push(column("Sliding variable, disturbance, events", sliding));
    }
    tabs.push(each_estimate(kind));
    Layout { root: Node::Tabs(None, tabs), timeline: SIM_TIME, duration: exp.duration }
}
