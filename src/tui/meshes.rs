//! The mesh list: the built-ins, the OBJ files under the given folders and the meshes of
//! the experiment files, with a name filter and the selection. Owns its state and draws
//! itself.
//!
//! Experiment meshes may carry a `pre` subdivision (the bunny after `loop:4` has 18
//! million triangles), so every entry loads lazily: the render job loads it the first
//! time it is selected, files and built-ins are loaded up front to show their counts.

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use crossterm::event::KeyCode;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, List, ListItem, ListState, Paragraph};
use ratatui::Frame;

use crate::experiment::Experiment;
use crate::mesh::{self, validate, PolyMesh};

/// The built-in meshes the list offers.
pub const BUILTIN_MESHES: [&str; 7] = [
    "builtin:icosphere:2",
    "builtin:uv-sphere:16x12",
    "builtin:torus:24x12",
    "builtin:ellipsoid:16x12",
    "builtin:cube",
    "builtin:cylinder:16",
    "builtin:cone:16",
];

/// A loaded mesh and whether its validation report or the loader found a problem.
#[derive(Debug, Clone)]
pub struct Loaded {
    pub mesh: Arc<PolyMesh>,
    pub warning: bool,
}

type Loader = Box<dyn Fn() -> crate::Result<PolyMesh> + Send + Sync>;

/// A mesh loaded on first use, once; the error loading it gave is kept.
pub struct LazyMesh {
    loader: Loader,
    cell: OnceLock<Result<Loaded, String>>,
}

impl std::fmt::Debug for LazyMesh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LazyMesh")
            .field("loaded", &self.cell.get())
            .finish()
    }
}

impl LazyMesh {
    /// A mesh `loader` makes when it is first asked for.
    pub fn new(loader: impl Fn() -> crate::Result<PolyMesh> + Send + Sync + 'static) -> LazyMesh {
        LazyMesh {
            loader: Box::new(loader),
            cell: OnceLock::new(),
        }
    }

    /// The mesh, loading and validating it on the first call.
    pub fn load(&self) -> &Result<Loaded, String> {
        self.cell.get_or_init(|| {
            let mesh = (self.loader)().map_err(|e| e.0)?;
            let warning = !mesh.warnings.is_empty() || validate::report(&mesh).has_warnings();
            Ok(Loaded {
                mesh: Arc::new(mesh),
                warning,
            })
        })
    }

    /// The mesh if it has been loaded (never loads).
    pub fn get(&self) -> Option<&Result<Loaded, String>> {
        self.cell.get()
    }
}

/// A mesh the list offers.
#[derive(Debug, Clone)]
pub struct MeshEntry {
    /// Where it comes from, as the list shows it (a source, or `experiment: source`).
    pub source: String,
    /// The name shown in the list: the experiment's name, a file name or a built-in.
    pub label: String,
    pub mesh: Arc<LazyMesh>,
}

impl MeshEntry {
    /// A built-in or an OBJ file, loaded now.
    pub fn load(source: &str) -> MeshEntry {
        let e = MeshEntry::lazy(source);
        let _ = e.mesh.load();
        e
    }

    /// A built-in or an OBJ file, loaded on first use.
    pub fn lazy(source: &str) -> MeshEntry {
        let label = source
            .strip_prefix("builtin:")
            .map(str::to_string)
            .unwrap_or_else(|| {
                Path::new(source)
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_else(|| source.to_string())
            });
        let s = source.to_string();
        MeshEntry {
            source: source.to_string(),
            label,
            mesh: Arc::new(LazyMesh::new(move || mesh::load(&s))),
        }
    }

    /// Every mesh of an experiment under its name, loaded as the experiment loads it
    /// (with its `pre` subdivision) on first use.
    pub fn of_experiment(e: &Arc<Experiment>) -> Vec<MeshEntry> {
        (0..e.meshes.len())
            .map(|i| {
                let m = &e.meshes[i];
                let pre = m.pre.map(|p| format!(" pre {p}")).unwrap_or_default();
                let e2 = Arc::clone(e);
                MeshEntry {
                    source: format!("{}: {}{pre}", e.stem, m.source),
                    label: m.name.clone(),
                    mesh: Arc::new(LazyMesh::new(move || {
                        crate::experiment::runner::load_mesh(&e2, &e2.meshes[i])
                    })),
                }
            })
            .collect()
    }
}

/// The built-in meshes, then the OBJ files under each directory (sorted, recursively).
pub fn discover(dirs: &[PathBuf]) -> Vec<String> {
    fn walk(dir: &Path, out: &mut Vec<String>) {
        let Ok(rd) = std::fs::read_dir(dir) else {
            return;
        };
        let mut paths: Vec<PathBuf> = rd.flatten().map(|e| e.path()).collect();
        paths.sort();
        for p in paths {
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("obj")) {
                out.push(p.to_string_lossy().into_owned());
            }
        }
    }
    let mut out: Vec<String> = BUILTIN_MESHES.iter().map(|s| s.to_string()).collect();
    for d in dirs {
        walk(d, &mut out);
    }
    out
}

/// The experiment files (`*.toml`, sorted) of `dir` that load; the errors of those that
/// do not, as `file: error`.
pub fn experiments(dir: &Path) -> (Vec<Arc<Experiment>>, Vec<String>) {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| rd.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    files.retain(|p| p.extension().is_some_and(|e| e == "toml"));
    files.sort();
    let (mut ok, mut errors) = (Vec::new(), Vec::new());
    for f in files {
        match Experiment::load(&f) {
            Ok(e) => ok.push(Arc::new(e)),
            Err(e) => errors.push(e.0),
        }
    }
    (ok, errors)
}

/// What a key did to the list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ListChange {
    /// Nothing visible changed.
    None,
    /// The filter or the list changed, the selected mesh did not.
    Redraw,
    /// Another mesh is selected.
    Selected,
}

/// The list component.
#[derive(Debug, Clone, Default)]
pub struct MeshList {
    pub entries: Vec<MeshEntry>,
    pub filter: String,
    /// Keys type into the filter.
    pub filtering: bool,
    /// Index into [`MeshList::visible`].
    pub selected: usize,
}

impl MeshList {
    pub fn new(entries: Vec<MeshEntry>) -> MeshList {
        MeshList {
            entries,
            ..Default::default()
        }
    }

    /// Indices of the meshes whose label or source (less the `builtin:` every built-in
    /// has) contains the filter, case-insensitive: `paper` finds the paper's meshes.
    pub fn visible(&self) -> Vec<usize> {
        let f = self.filter.to_lowercase();
        (0..self.entries.len())
            .filter(|&i| {
                let e = &self.entries[i];
                let source = e.source.replace("builtin:", "");
                e.label.to_lowercase().contains(&f) || source.to_lowercase().contains(&f)
            })
            .collect()
    }

    /// The selected entry, if the filter leaves any.
    pub fn selected(&self) -> Option<&MeshEntry> {
        self.visible().get(self.selected).map(|&i| &self.entries[i])
    }

    /// Move the selection one down (`down`) or up.
    pub fn step(&mut self, down: bool) -> ListChange {
        let n = self.visible().len();
        let before = self.selected;
        self.selected = if down {
            (self.selected + 1).min(n.saturating_sub(1))
        } else {
            self.selected.saturating_sub(1)
        };
        if self.selected == before {
            ListChange::None
        } else {
            ListChange::Selected
        }
    }

    /// A key while filtering: type, erase, keep (Enter) or clear (Esc) the filter.
    pub fn filter_key(&mut self, code: KeyCode) -> ListChange {
        let before = self.selected().map(|m| m.source.clone());
        match code {
            KeyCode::Enter => {
                self.filtering = false;
                return ListChange::Redraw;
            }
            KeyCode::Up | KeyCode::Down => return self.step(code == KeyCode::Down),
            KeyCode::Char(c) => self.filter.push(c),
            KeyCode::Backspace => {
                self.filter.pop();
            }
            KeyCode::Esc => {
                self.filter.clear();
                self.filtering = false;
            }
            _ => return ListChange::None,
        }
        let visible = self.visible();
        self.selected = before
            .as_ref()
            .and_then(|s| visible.iter().position(|&i| &self.entries[i].source == s))
            .unwrap_or(0);
        let after = self.selected().map(|m| m.source.clone());
        if after.is_some() && after != before {
            ListChange::Selected
        } else {
            ListChange::Redraw
        }
    }

    /// Draw the list: a mark (`!` warning, `x` error), the name, vertices and faces
    /// (`?` until an experiment mesh is loaded), and the selected entry's source.
    pub fn draw(&self, f: &mut Frame, area: Rect) {
        let visible = self.visible();
        let label_w = (area.width as usize).saturating_sub(2 + 16).max(4);
        let items: Vec<ListItem> = visible
            .iter()
            .map(|&i| {
                let e = &self.entries[i];
                let (mark, v, fcount, style) = match e.mesh.get() {
                    Some(Ok(l)) => (
                        if l.warning { "!" } else { " " },
                        l.mesh.positions.len().to_string(),
                        l.mesh.face_count().to_string(),
                        if l.warning {
                            Style::new().fg(Color::Yellow)
                        } else {
                            Style::new()
                        },
                    ),
                    Some(Err(_)) => ("x", "-".into(), "-".into(), Style::new().fg(Color::Red)),
                    None => (" ", "?".into(), "?".into(), Style::new()),
                };
                let label: String = e.label.chars().take(label_w).collect();
                ListItem::new(Line::styled(
                    format!("{mark} {label:<label_w$} {v:>6} {fcount:>6}"),
                    style,
                ))
            })
            .collect();
        let title = if self.filtering || !self.filter.is_empty() {
            format!(
                " Meshes /{}{} ",
                self.filter,
                if self.filtering { "_" } else { "" }
            )
        } else {
            " Meshes ".to_string()
        };
        let header = format!("  {:<label_w$} {:>6} {:>6}", "name", "verts", "faces");
        let source: String = self
            .selected()
            .map(|e| e.source.chars().take(area.width as usize).collect())
            .unwrap_or_default();
        let block = Block::bordered()
            .title(title)
            .title_bottom(Line::from(source).style(Style::new().add_modifier(Modifier::DIM)));
        let inner = block.inner(area);
        f.render_widget(block, area);
        let [head, body] =
            Layout::vertical([Constraint::Length(1), Constraint::Min(0)]).areas(inner);
        f.render_widget(
            Paragraph::new(header).style(Style::new().add_modifier(Modifier::BOLD)),
            head,
        );
        let mut state =
            ListState::default().with_selected((!visible.is_empty()).then_some(self.selected));
        f.render_stateful_widget(
            List::new(items).highlight_style(Style::new().add_modifier(Modifier::REVERSED)),
            body,
            &mut state,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discovery_lists_builtins_then_obj_files() {
        let dir = std::env::temp_dir().join(format!("lagrt-disc-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        std::fs::write(dir.join("sub/b.obj"), "").unwrap();
        std::fs::write(dir.join("a.OBJ"), "").unwrap();
        std::fs::write(dir.join("notes.txt"), "").unwrap();
        let found = discover(std::slice::from_ref(&dir));
        assert_eq!(&found[..7], &BUILTIN_MESHES.map(String::from));
        assert_eq!(found.len(), 9);
        assert!(found[7].ends_with("a.OBJ") && found[8].ends_with("b.obj"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn experiment_meshes_are_listed_under_their_names_and_load_with_pre() {
        let dir = std::env::temp_dir().join(format!("lagrt-exp-list-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("tiny.toml"),
            "methods = [\"flat\"]\n[[meshes]]\nname = \"m1-cube\"\nsource = \"builtin:cube\"\n\
             [[meshes]]\nname = \"m2-ico\"\nsource = \"builtin:icosphere:1\"\npre = \"loop:1\"\n",
        )
        .unwrap();
        std::fs::write(dir.join("broken.toml"), "methods = 3\n").unwrap();
        let (found, errors) = experiments(&dir);
        assert_eq!(found.len(), 1);
        assert_eq!(errors.len(), 1, "{errors:?}");
        assert!(errors[0].contains("broken.toml"), "{errors:?}");
        let entries = MeshEntry::of_experiment(&found[0]);
        let labels: Vec<&str> = entries.iter().map(|e| e.label.as_str()).collect();
        assert_eq!(labels, ["m1-cube", "m2-ico"]);
        assert_eq!(entries[0].source, "tiny: builtin:cube");
        assert_eq!(entries[1].source, "tiny: builtin:icosphere:1 pre loop:1");
        assert!(
            entries[1].mesh.get().is_none(),
            "not loaded before it is used"
        );
        let m = &entries[1].mesh.load().as_ref().unwrap().mesh;
        // loop:1 of the 80-triangle icosphere: 4 x 80 faces.
        assert_eq!((m.name.as_str(), m.face_count()), ("m2-ico", 320));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_filter_matches_names_and_sources_and_keeps_the_selection() {
        let mut l = MeshList::new(
            ["builtin:icosphere:1", "builtin:cube", "builtin:torus:8x6"]
                .iter()
                .map(|s| MeshEntry::lazy(s))
                .collect(),
        );
        assert_eq!(l.step(true), ListChange::Selected);
        assert_eq!(l.step(true), ListChange::Selected);
        assert_eq!(l.step(true), ListChange::None, "the end of the list");
        l.filtering = true;
        assert_eq!(l.filter_key(KeyCode::Char('T')), ListChange::Redraw);
        assert_eq!(l.visible(), vec![2]);
        assert_eq!(l.filter_key(KeyCode::Char('x')), ListChange::Redraw);
        assert!(l.selected().is_none());
        assert_eq!(l.filter_key(KeyCode::Esc), ListChange::Selected);
        assert_eq!(l.selected().unwrap().label, "icosphere:1");
        l.filter = "builtin".into();
        assert!(
            l.visible().is_empty(),
            "the prefix every built-in has finds nothing"
        );
    }
}
