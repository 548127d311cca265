//! Output files: JSON views of plans, the map's CSV/JSON, and its picture (PNG).

use crate::base::model::Chain;
use crate::error::{Error, Result};
use crate::plan::common::structure::paper_type;
use crate::plan::indirect::extremal::Extremal;
use crate::plan::indirect::map::OptimumMap;
use plotters::prelude::{
    ChartContext, Color as _, DrawingArea, DrawingBackend, SeriesLabelPosition, BLACK, WHITE,
};
use serde_json::{json, Value};
use std::path::Path;

pub use crate::base::atomic::write_atomic;

/// The JSON object of one extremal (the `solve --json` contract).
pub fn extremal_json(e: &Extremal) -> Value {
    let c = &e.certificate;
    json!({
        "T": e.t_final,
        "phi_b": e.rest_goal().phi_b,
        "psi_b": e.rest_goal().psi_b,
        "switches_u1": e.switches[0],
        "switches_u2": e.switches[1],
        "structure": {"u1": e.structure.signs(0), "u2": e.structure.signs(1)},
        "paper_type": paper_type(&e.structure),
        "terminal_error": c.terminal_error,
        "certificate": {
            "hamiltonian_max_abs": c.hamiltonian_max_abs,
            "switch_residual_max": c.switch_residual_max,
            "sign_violations": c.sign_violations,
            "near_singular_samples": c.near_singular_samples,
            "consistent": c.consistent,
            "joint_limit_violations": c.joint_limit_violations,
            "optimal": c.optimal,
        },
        "p0": e.p0,
        "newton_iterations": e.shooting().map(|s| s.iterations),
        "grid_steps": e.shooting().map(|s| s.n_steps),
    })
}

/// The `map --json` object.
pub fn map_json(m: &OptimumMap) -> Value {
    let points: Vec<Value> = (0..m.grid.len())
        .map(|i| {
            let best = m.best(i);
            let cands: Vec<Value> = (0..m.families.len())
                .filter_map(|f| {
                    m.solutions[f][i].as_ref().map(|e| {
                        json!({"structure": e.structure.to_string(), "type": m.families[f].kind, "psi_b": e.rest_goal().psi_b, "T": e.t_final})
                    })
                })
                .collect();
            json!({
                "phi_b": m.grid[i],
                "T": best.map(|f| m.solutions[f][i].as_ref().unwrap().t_final),
                "psi_b": best.map(|f| m.families[f].psi_b),
                "structure": best.map(|f| m.families[f].structure.to_string()),
                "type": best.map(|f| m.families[f].kind.clone()),
                "candidates": cands,
            })
        })
        .collect();
    json!({"boundaries": m.boundaries, "points": points})
}

/// `optimal_map.csv`: phi_b, best T, its psi_b, structure and type, then T of every
/// family (empty where it has no certified extremal).
pub fn map_csv(m: &OptimumMap) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header: Vec<String> = ["phi_b", "T_best_s", "psi_b", "structure", "type"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    header.extend(m.families.iter().map(|f| format!("T_type{}_s", f.kind)));
    w.write_record(&header).expect("in-memory csv");
    for i in 0..m.grid.len() {
        let mut row: Vec<String> = vec![format!("{}", m.grid[i])];
        match m.best(i) {
            Some(b) => {
                let f = &m.families[b];
                row.push(format!("{}", m.solutions[b][i].as_ref().unwrap().t_final));
                row.push(format!("{}", f.psi_b));
                row.push(f.structure.to_string());
                row.push(f.kind.clone());
            }
            None => row.extend(std::iter::repeat_n(String::new(), 4)),
        }
        row.extend((0..m.families.len()).map(|f| {
            m.solutions[f][i]
                .as_ref()
                .map_or(String::new(), |e| format!("{}", e.t_final))
        }));
        w.write_record(&row).expect("in-memory csv");
    }
    String::from_utf8(w.into_inner().expect("in-memory csv")).expect("utf-8")
}

/// Draws T(phi_b) per type with the global optimum and the boundaries (PNG).
pub fn map_png(m: &OptimumMap, chain: &Chain<2>, path: &Path) -> Result<()> {
    write_png(path, |tmp| draw_map(m, chain, path, tmp))
}

/// Draws a PNG through a temporary file renamed into place when complete.
fn write_png(path: &Path, draw: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    load_font()?;
    // The encoder picks the format from the extension: keep .png on the temporary file.
    let stem = path
        .file_stem()
        .map_or_else(|| "plot".into(), |n| n.to_string_lossy().into_owned());
    let tmp = path.with_file_name(format!(".{stem}.tmp{}.png", std::process::id()));
    match draw(&tmp) {
        Ok(()) => crate::base::atomic::commit_temp(&tmp, path),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

fn draw_map(m: &OptimumMap, chain: &Chain<2>, path: &Path, tmp: &Path) -> Result<()> {
    use plotters::prelude::*;
    let err = |e: String| plot_error(path, e);
    {
        let root = BitMapBackend::new(tmp, (1400, 850)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let tmax = m
            .solutions
            .iter()
            .flatten()
            .flatten()
            .map(|e| e.t_final)
            .fold(0.0, f64::max)
            * 1.05;
        let mut ch = ChartBuilder::on(&root)
            .caption("Time-optimal rest-to-rest motion of the 2-link arm: T(phi_b) per switching structure", ("sans-serif", 26))
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..std::f64::consts::PI, 0.0..tmax)
            .map_err(|e| err(e.to_string()))?;
        ch.configure_mesh()
            .x_desc("phi_b (rad), target of joint 1")
            .y_desc("T (s)")
            .label_style(("sans-serif", 18))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        let best: Vec<(f64, f64)> = (0..m.grid.len())
            .filter_map(|i| {
                m.best(i)
                    .map(|f| (m.grid[i], m.solutions[f][i].as_ref().unwrap().t_final))
            })
            .collect();
        // One band per run of the best; a jump of T (where a family ends) breaks it.
        let mut runs: Vec<Vec<(f64, f64)>> = Vec::new();
        for p in best {
            match runs.last_mut() {
                Some(r) if (r.last().unwrap().1 - p.1).abs() < 0.05 => r.push(p),
                _ => runs.push(vec![p]),
            }
        }
        let band = RGBColor(205, 205, 205);
        for (k, r) in runs.into_iter().enumerate() {
            let series = ch
                .draw_series(LineSeries::new(r, band.stroke_width(12)))
                .map_err(|e| err(e.to_string()))?;
            if k == 0 {
                series
                    .label("best certified bang-bang extremal (global optimum)")
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], band.stroke_width(8))
                    });
            }
        }
        let colors = [
            RGBColor(31, 119, 180),
            RGBColor(174, 199, 232),
            RGBColor(255, 127, 14),
            RGBColor(255, 187, 120),
            RGBColor(44, 160, 44),
            RGBColor(214, 39, 40),
            RGBColor(148, 103, 189),
            RGBColor(140, 86, 75),
        ];
        // Mirror twins (equal T) first and wider, so that both stay visible.
        let mut order: Vec<usize> = (0..m.families.len()).collect();
        order.sort_by_key(|&f| !m.families[f].kind.ends_with('\''));
        for f in order {
            let fam = &m.families[f];
            let pts: Vec<(f64, f64)> = (0..m.grid.len())
                .filter_map(|i| m.solutions[f][i].as_ref().map(|e| (m.grid[i], e.t_final)))
                .collect();
            if pts.is_empty() {
                continue;
            }
            let c = colors[f % colors.len()];
            let w = if fam.kind.ends_with('\'') { 6 } else { 2 };
            ch.draw_series(LineSeries::new(pts, c.stroke_width(w)))
                .map_err(|e| err(e.to_string()))?
                .label(fam.label())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3))
                });
        }
        // Rigid-arm motion (psi = 0 held, u2 = M21/M11 u1): a feasible upper bound for
        // psi_b = 0 where the model allows it.
        let rigid: Vec<(f64, f64)> = m
            .grid
            .iter()
            .filter_map(|&p| crate::plan::indirect::rigid::time(chain, p).map(|t| (p, t)))
            .filter(|p| p.1 <= tmax)
            .collect();
        ch.draw_series(LineSeries::new(rigid, BLACK.mix(0.5).stroke_width(1)))
            .map_err(|e| err(e.to_string()))?
            .label("rigid arm, psi = 0 held (feasible, not bang-bang)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.5)));
        for b in m.boundaries.iter().filter(|b| b.scope == "global") {
            ch.draw_series(LineSeries::new(
                vec![(b.phi_b, 0.0), (b.phi_b, tmax)],
                RED.mix(0.6).stroke_width(1),
            ))
            .map_err(|e| err(e.to_string()))?;
            ch.draw_series(std::iter::once(Text::new(
                format!("{:.4} ({})", b.phi_b, b.kind),
                (b.phi_b + 0.01, tmax * 0.08),
                ("sans-serif", 16).into_font().color(&RED),
            )))
            .map_err(|e| err(e.to_string()))?;
        }
        legend_and_present(&mut ch, &root, SeriesLabelPosition::LowerRight).map_err(err)?;
    }
    Ok(())
}

/// A plot of `path` that could not be drawn.
fn plot_error(path: &Path, message: String) -> Error {
    Error::Output {
        path: path.to_path_buf(),
        what: "plotting failed",
        message,
    }
}

/// Why the plot font could not be registered (kept once, for every later plot).
#[derive(Clone, Debug)]
enum FontError {
    /// This font file exists but plotters refused it.
    Unusable(&'static str),
    /// None of the candidates exists.
    Missing,
}

impl From<FontError> for Error {
    fn from(e: FontError) -> Error {
        match e {
            FontError::Unusable(c) => Error::Parse {
                path: c.into(),
                message: "not a usable font".into(),
            },
            FontError::Missing => Error::Unavailable(
                "no font for the plot: install Debian's fonts-dejavu-core (apt-get install -y fonts-dejavu-core)"
                    .into(),
            ),
        }
    }
}

/// Registers the plot font (Debian's DejaVu Sans); an error says which package to install.
pub fn load_font() -> Result<()> {
    use std::sync::OnceLock;
    static DONE: OnceLock<std::result::Result<(), FontError>> = OnceLock::new();
    DONE.get_or_init(|| {
        let candidates = [
            "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/TTF/DejaVuSans.ttf",
        ];
        for c in candidates {
            if let Ok(bytes) = std::fs::read(c) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                return plotters::style::register_font(
                    "sans-serif",
                    plotters::style::FontStyle::Normal,
                    bytes,
                )
                .map_err(|_| FontError::Unusable(c));
            }
        }
        Err(FontError::Missing)
    })
    .clone()
    .map_err(Error::from)
}

/// The phase plane of a path plan as a PNG: the velocity limit curve mu_max(lambda), the
/// optimal profile mu(lambda) and its switching points by kind.
pub fn phase_png(s: &crate::plan::path::PhaseSolution, title: &str, path: &Path) -> Result<()> {
    write_png(path, |tmp| draw_phase(s, title, path, tmp))
}

/// The limit curve split into finite runs, clipped at `top` for drawing.
pub fn limit_curve_runs(s: &crate::plan::path::PhaseSolution, top: f64) -> Vec<Vec<(f64, f64)>> {
    let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for &(l, m) in &s.limit_curve {
        if m.is_finite() {
            runs.last_mut().expect("run").push((l, m.min(top)));
        } else if !runs.last().expect("run").is_empty() {
            runs.push(Vec::new());
        }
    }
    runs.retain(|r| r.len() > 1);
    runs
}

fn draw_phase(
    s: &crate::plan::path::PhaseSolution,
    title: &str,
    path: &Path,
    tmp: &Path,
) -> Result<()> {
    use crate::plan::path::SwitchKind;
    use plotters::prelude::*;
    let err = |e: String| plot_error(path, e);
    let peak = s.samples().iter().map(|p| p.1).fold(0.0, f64::max);
    let top = 2.0 * peak.max(1e-6);
    {
        let root = BitMapBackend::new(tmp, (1200, 700)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let mut ch = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 24))
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..1.0, 0.0..top)
            .map_err(|e| err(e.to_string()))?;
        ch.configure_mesh()
            .x_desc("lambda (path parameter)")
            .y_desc("mu = dlambda/dt (1/s)")
            .label_style(("sans-serif", 18))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        let red = RGBColor(214, 39, 40);
        for (k, r) in limit_curve_runs(s, top).into_iter().enumerate() {
            let series = ch
                .draw_series(LineSeries::new(r, red.stroke_width(2)))
                .map_err(|e| err(e.to_string()))?;
            if k == 0 {
                series
                    .label("velocity limit curve mu_max(lambda) (clipped at 2x the peak speed)")
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], red.stroke_width(3))
                    });
            }
        }
        let blue = RGBColor(31, 119, 180);
        ch.draw_series(LineSeries::new(
            s.samples().iter().map(|p| (p.0, p.1)),
            blue.stroke_width(3),
        ))
        .map_err(|e| err(e.to_string()))?
        .label(format!(
            "time-optimal profile mu(lambda), T = {:.6} s",
            s.t_final
        ))
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(3)));
        for (kind, c) in [
            (SwitchKind::Crossing, BLACK),
            (SwitchKind::Tangent, RGBColor(44, 160, 44)),
            (SwitchKind::Singular, RGBColor(148, 103, 189)),
            (SwitchKind::Discontinuous, RGBColor(255, 127, 14)),
            (SwitchKind::Slide, RGBColor(140, 86, 75)),
        ] {
            let pts: Vec<(f64, f64)> = s
                .switch_points
                .iter()
                .filter(|p| p.kind == kind)
                .map(|p| (p.lambda, p.mu))
                .collect();
            if pts.is_empty() {
                continue;
            }
            ch.draw_series(pts.into_iter().map(|p| Circle::new(p, 7, c.filled())))
                .map_err(|e| err(e.to_string()))?
                .label(format!("{kind:?} switching point").to_lowercase())
                .legend(move |(x, y)| Circle::new((x + 10, y), 6, c.filled()));
        }
        legend_and_present(&mut ch, &root, SeriesLabelPosition::UpperRight).map_err(err)?;
    }
    Ok(())
}

/// Draws `ch`'s series legend at `pos` on a white box, then writes `root` out.
fn legend_and_present<'a, DB, CT>(
    ch: &mut ChartContext<'a, DB, CT>,
    root: &DrawingArea<DB, plotters::coord::Shift>,
    pos: SeriesLabelPosition,
) -> std::result::Result<(), String>
where
    DB: DrawingBackend + 'a,
    CT: plotters::coord::CoordTranslate,
{
    ch.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .position(pos)
        .draw()
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())
}
