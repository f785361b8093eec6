//! The layout a recording opens with, logged as blueprint data.
//!
//! rerun 0.36.3's Rust blueprint builder has no setter for a view's properties (its
//! `add_property` is crate-private), so a time-series view cannot be told its x range:
//! the viewer's fallback for a `tick` timeline longer than 2 000 ticks is the cursor
//! ± 1 000 ticks, a tenth of a 10 s run. The blueprint is itself data, so this module
//! logs it directly, the way the builder does (containers under `container/<id>`,
//! views under `view/<id>`, a property archetype under `view/<id>/<Archetype>`,
//! visualizer overrides under the view's override path), and adds what the builder
//! cannot: every time-series view gets `TimeAxis:view_range` = 0 .. the end of the
//! timeline, and single-series plots of a multi-series entity get a `visible_series`
//! override. The names of these paths are the viewer's
//! (`re_viewport_blueprint::entity_path_for_view_property`).
//!
//! Each time-series view's range and legend come from its width at the README's window
//! size (`crate::review::geometry`): readable time labels, the legend in a margin at the
//! right of the data, none where the title names the one series.

use re_sdk::blueprint::components::{
    AutoLayout, AutoViews, ContainerKind, Corner2D, GridColumns, IncludedContent, PanelState, PlayState,
    QueryExpression, RootContainer, TimelineName, ViewClass,
};
use re_sdk::blueprint::Visualizer;
use re_sdk::external::re_log_types::BlueprintActivationCommand;
use re_sdk::{AsComponents, EntityPath, RecordingStream, RecordingStreamBuilder};
use re_sdk_types::blueprint::archetypes::{
    ActiveVisualizers, ContainerBlueprint, PanelBlueprint, PlotLegend, TimeAxis, TimePanelBlueprint, ViewBlueprint,
    ViewContents, ViewportBlueprint, VisualizerInstruction,
};
use re_sdk_types::components::Name;
use re_sdk_types::datatypes::{TimeInt, TimeRange, TimeRangeBoundary};

use crate::review::geometry;

/// A view's kind (rerun's view class).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewKind {
    /// Scalars over time.
    TimeSeries,
    /// Text log.
    TextLog,
    /// Images (a picture drawn by the supervisor).
    Spatial2D,
}

impl ViewKind {
    fn class(self) -> &'static str {
        match self {
            ViewKind::TimeSeries => "TimeSeries",
            ViewKind::TextLog => "TextLog",
            ViewKind::Spatial2D => "2D",
        }
    }
}

/// One view: what it shows and how.
#[derive(Debug)]
pub struct View {
    id: uuid::Uuid,
    kind: ViewKind,
    name: String,
    contents: Vec<String>,
    /// `(entity, visible series)` overrides of `SeriesLines:visible_series`.
    visible_series: Vec<(String, Vec<bool>)>,
    /// The legend's longest name [characters], if the plot draws one.
    legend: Option<usize>,
}

impl View {
    /// A view named `name` showing the entities (query expressions) `contents`.
    pub fn new(kind: ViewKind, name: impl Into<String>, contents: &[&str]) -> View {
        View {
            id: uuid::Uuid::new_v4(),
            kind,
            name: name.into(),
            contents: contents.iter().map(|c| c.to_string()).collect(),
            visible_series: Vec::new(),
            legend: None,
        }
    }

    /// A legend of `names` (the series it shows), in a margin right of the data; none
    /// for one series (the title names it).
    pub fn legend<S: AsRef<str>>(mut self, names: &[S]) -> View {
        self.legend = (names.len() > 1).then(|| names.iter().map(|n| n.as_ref().chars().count()).max().unwrap_or(0));
        self
    }

    /// Shows only series `index` of the `n`-series entity `entity` in this view.
    pub fn only_series(mut self, entity: &str, index: usize, n: usize) -> View {
        self.visible_series.push((entity.to_string(), (0..n).map(|i| i == index).collect()));
        self
    }

    /// The view's blueprint entity (`view/<id>`).
    fn path(&self) -> String {
        format!("view/{}", self.id)
    }
}

/// A container or a view.
#[derive(Debug)]
pub enum Node {
    /// Children in a grid with this many columns.
    Grid(Option<String>, u32, Vec<Node>),
    /// Children as tabs.
    Tabs(Option<String>, Vec<Node>),
    /// Children side by side, equally wide.
    Row(Option<String>, Vec<Node>),
    /// Children one above the other, full width.
    Column(Option<String>, Vec<Node>),
    /// A view.
    View(View),
}

/// The whole layout: the root container, the timeline it opens on, the run's length.
#[derive(Debug)]
pub struct Layout {
    /// The root (a grid or tabs).
    pub root: Node,
    /// Timeline selected on opening.
    pub timeline: &'static str,
    /// The run's length [s] (the time axes span it and the legends' margin).
    pub duration: f64,
}

/// Logs `layout` as a blueprint of `app_id` and sends it on `stream`, active at once.
pub fn send(stream: &RecordingStream, app_id: &'static str, layout: &Layout) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("blueprint: {e}");
    let (bp, storage) = RecordingStreamBuilder::new(app_id).blueprint().memory().map_err(|e| err(&e))?;
    // The viewer reads blueprint data on this timeline.
    bp.set_time_sequence("blueprint", 0);
    let (root, _) = log_node(&bp, &layout.root, 1.0, layout.duration, None).map_err(|e| err(&e))?;
    let viewport = ViewportBlueprint::new()
        .with_root_container(RootContainer(root.into()))
        .with_auto_layout(AutoLayout(false.into()))
        .with_auto_views(AutoViews(false.into()));
    let collapsed = PanelBlueprint::new().with_state(PanelState::Collapsed);
    // Paused on the chosen timeline: every plot shows the whole run, like the paper's
    // figures (following the cursor would show a trailing window only).
    let time_panel = TimePanelBlueprint::new()
        .with_state(PanelState::Collapsed)
        .with_timeline(TimelineName::from(layout.timeline))
        .with_play_state(PlayState::Paused);
    let logs: [(&str, &dyn AsComponents); 4] = [
        ("viewport", &viewport),
        ("blueprint_panel", &collapsed),
        ("selection_panel", &collapsed),
        ("time_panel", &time_panel),
    ];
    for (path, arch) in logs {
        bp.log(path, arch).map_err(|e| err(&e))?;
    }
    bp.flush_blocking().map_err(|e| err(&e))?;
    let msgs = storage.take();
    let blueprint_id = msgs.first().map(|m| m.store_id().clone()).ok_or_else(|| err(&"nothing logged"))?;
    stream.send_blueprint(msgs, BlueprintActivationCommand { blueprint_id, make_active: true, make_default: true });
    Ok(())
}

/// The view range of a time-series view: 0 .. `end` seconds (the data's start is t = 0,
/// tick 0).
pub fn time_range(end: f64) -> TimeRange {
    let ns = (end * 1e9).round() as i64;
    TimeRange { start: TimeRangeBoundary::Absolute(TimeInt(0)), end: TimeRangeBoundary::Absolute(TimeInt(ns)) }
}

/// The end [s] of the time axis of time-series view `v` with `width` of the window.
fn view_end(v: &View, width: f64, duration: f64) -> f64 {
    let legend = v.legend.map_or(geometry::END_MARGIN, geometry::legend_width);
    geometry::time_range(duration, geometry::plot_width(width), legend)
}

/// Logs a node (children first) that has `width` of the window's width, and returns
/// its id and blueprint path. The time-series views stacked in a column share one time
/// range (the longest any of them needs), so their time axes have one scale (each
/// plot's value labels still shift it by their width, a few tens of points at most).
fn log_node(
    bp: &RecordingStream,
    node: &Node,
    width: f64,
    duration: f64,
    end: Option<f64>,
) -> re_sdk::RecordingStreamResult<(uuid::Uuid, String)> {
    let (kind, name, columns, children) = match node {
        Node::View(v) => {
            log_view(bp, v, end.unwrap_or_else(|| view_end(v, width, duration)))?;
            return Ok((v.id, v.path()));
        }
        Node::Grid(name, columns, children) => (ContainerKind::Grid, name, Some(*columns), children),
        Node::Tabs(name, children) => (ContainerKind::Tabs, name, None, children),
        Node::Row(name, children) => (ContainerKind::Horizontal, name, None, children),
        Node::Column(name, children) => (ContainerKind::Vertical, name, None, children),
    };
    let child_width = match node {
        Node::Grid(_, columns, _) => width / (*columns).max(1) as f64,
        Node::Row(..) => width / children.len().max(1) as f64,
        _ => width,
    };
    let shared = match node {
        Node::Column(..) => children
            .iter()
            .filter_map(|c| match c {
                Node::View(v) if v.kind == ViewKind::TimeSeries => Some(view_end(v, child_width, duration)),
                _ => None,
            })
            .reduce(f64::max),
        _ => None,
    };
    let mut paths = Vec::with_capacity(children.len());
    for child in children {
        paths.push(log_node(bp, child, child_width, duration, shared)?.1);
    }
    let mut arch =
        ContainerBlueprint::new(kind).with_contents(paths.iter().map(|p| IncludedContent(p.as_str().into())));
    if let Some(name) = name {
        arch = arch.with_display_name(Name(name.as_str().into()));
    }
    if let Some(columns) = columns {
        arch = arch.with_grid_columns(GridColumns(columns.into()));
    }
    let id = uuid::Uuid::new_v4();
    let path = format!("container/{id}");
    bp.log(path.as_str(), &arch)?;
    Ok((id, path))
}

/// Logs a view; a time series with its time axis ending at `end` [s].
fn log_view(bp: &RecordingStream, v: &View, end: f64) -> re_sdk::RecordingStreamResult<()> {
    let path = v.path();
    let contents = ViewContents::new(v.contents.iter().map(|q| QueryExpression(q.as_str().into())));
    bp.log(format!("{path}/ViewContents"), &contents)?;
    let arch = ViewBlueprint::new(ViewClass(v.kind.class().into()))
        .with_display_name(Name(v.name.as_str().into()))
        .with_space_origin("/");
    bp.log(path.as_str(), &arch)?;
    if v.kind == ViewKind::TimeSeries {
        bp.log(format!("{path}/TimeAxis"), &TimeAxis::new().with_view_range(time_range(end)))?;
        let legend = match v.legend {
            Some(_) => PlotLegend::new().with_visible(true).with_corner(Corner2D::RightTop),
            None => PlotLegend::new().with_visible(false),
        };
        bp.log(format!("{path}/PlotLegend"), &legend)?;
    }
    for (entity, visible) in &v.visible_series {
        let lines = re_sdk_types::archetypes::SeriesLines::update_fields().with_visible_series(visible.iter().copied());
        let visualizer: Visualizer = (&lines).into();
        let base = ViewContents::blueprint_base_visualizer_path_for_entity(v.id, &EntityPath::from(entity.as_str()));
        let instance = base.join(&EntityPath::from_single_string(visualizer.id.0.to_string()));
        bp.log(instance.clone(), &VisualizerInstruction::new(visualizer.visualizer_type.clone()))?;
        bp.log_serialized_batches(instance, false, visualizer.overrides.iter().cloned())?;
        bp.log(base, &ActiveVisualizers::new([visualizer.id]))?;
    }
    Ok(())
}
