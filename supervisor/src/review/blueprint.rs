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

use re_sdk::blueprint::components::{
    AutoLayout, AutoViews, ContainerKind, GridColumns, IncludedContent, PanelState, PlayState, QueryExpression,
    RootContainer, TimelineName, ViewClass,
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

/// A view's kind (rerun's view class).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewKind {
    /// Scalars over time.
    TimeSeries,
    /// One bar chart.
    BarChart,
    /// Text log.
    TextLog,
}

impl ViewKind {
    fn class(self) -> &'static str {
        match self {
            ViewKind::TimeSeries => "TimeSeries",
            ViewKind::BarChart => "BarChart",
            ViewKind::TextLog => "TextLog",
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
    /// Whether the plot draws its legend (the viewer's default: yes).
    legend: bool,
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
            legend: true,
        }
    }

    /// Draws no legend (a plot whose title says what it shows).
    pub fn without_legend(mut self) -> View {
        self.legend = false;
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
    /// A view.
    View(View),
}

/// The whole layout: the root container, the timeline it opens on.
#[derive(Debug)]
pub struct Layout {
    /// The root (a grid or tabs).
    pub root: Node,
    /// Timeline selected on opening.
    pub timeline: &'static str,
}

/// Logs `layout` as a blueprint of `app_id` and sends it on `stream`, active at once.
pub fn send(stream: &RecordingStream, app_id: &'static str, layout: &Layout) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("blueprint: {e}");
    let (bp, storage) = RecordingStreamBuilder::new(app_id).blueprint().memory().map_err(|e| err(&e))?;
    // The viewer reads blueprint data on this timeline.
    bp.set_time_sequence("blueprint", 0);
    let (root, _) = log_node(&bp, &layout.root).map_err(|e| err(&e))?;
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

/// The view range of every time-series view: 0 .. the end of the timeline, whatever
/// its length (the data's start is t = 0, tick 0).
pub fn whole_run() -> TimeRange {
    TimeRange { start: TimeRangeBoundary::Absolute(TimeInt(0)), end: TimeRangeBoundary::Infinite }
}

/// Logs a node (children first) and returns its id and blueprint path.
fn log_node(bp: &RecordingStream, node: &Node) -> re_sdk::RecordingStreamResult<(uuid::Uuid, String)> {
    let (kind, name, columns, children) = match node {
        Node::View(v) => {
            log_view(bp, v)?;
            return Ok((v.id, v.path()));
        }
        Node::Grid(name, columns, children) => (ContainerKind::Grid, name, Some(*columns), children),
        Node::Tabs(name, children) => (ContainerKind::Tabs, name, None, children),
    };
    let mut paths = Vec::with_capacity(children.len());
    for child in children {
        paths.push(log_node(bp, child)?.1);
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

fn log_view(bp: &RecordingStream, v: &View) -> re_sdk::RecordingStreamResult<()> {
    let path = v.path();
    let contents = ViewContents::new(v.contents.iter().map(|q| QueryExpression(q.as_str().into())));
    bp.log(format!("{path}/ViewContents"), &contents)?;
    let arch = ViewBlueprint::new(ViewClass(v.kind.class().into()))
        .with_display_name(Name(v.name.as_str().into()))
        .with_space_origin("/");
    bp.log(path.as_str(), &arch)?;
    if v.kind == ViewKind::TimeSeries {
        bp.log(format!("{path}/TimeAxis"), &TimeAxis::new().with_view_range(whole_run()))?;
        if !v.legend {
            bp.log(format!("{path}/PlotLegend"), &PlotLegend::new().with_visible(false))?;
        }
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
