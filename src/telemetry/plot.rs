//! SVG pictures of planar plans (the paper's Fig. 10): obstacle cells, the desired
//! trajectory (dashed), the end-frame path traced under constant speed (solid), the
//! first and last configurations in black and the ones between in grey.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::collision::{CellSet, Grid};
use crate::kinematics::{Chain, Code, Pose, VgtModule};
use crate::planner::Plan;

/// A picture that could not be written; one line naming the file.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error(transparent)]
    File(#[from] super::files::WriteError),
    #[error("{}: cannot draw: {message}", path.display())]
    Draw {
        path: std::path::PathBuf,
        message: String,
    },
}

/// A drawing step that failed (plotters' errors are generic over the backend).
#[derive(Debug)]
struct DrawFailure(String);

fn draw(e: impl std::fmt::Display) -> DrawFailure {
    DrawFailure(e.to_string())
}

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// Draw an SVG of `size` into a temporary sibling of `path`, then rename it into place.
fn write_svg(
    path: &Path,
    size: (u32, u32),
    paint: impl FnOnce(&Area<'_>) -> Result<(), DrawFailure>,
) -> Result<(), PlotError> {
    super::files::create_parent(path)?;
    let tmp = super::files::temp_for(path)?;
    {
        let root = SVGBackend::new(&tmp, size).into_drawing_area();
        paint(&root)
            .and_then(|()| root.present().map_err(draw))
            .map_err(|DrawFailure(message)| {
                let _ = std::fs::remove_file(&tmp);
                super::files::settle_temporary(&tmp);
                PlotError::Draw {
                    path: path.to_owned(),
                    message,
                }
            })?;
    }
    Ok(super::files::rename_into_place(&tmp, path)?)
}

type Chart<'a, 'b> = ChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// The series legend of `chart` at `position`, on a white box with a black border.
fn draw_legend<'a, 'b: 'a>(
    chart: &mut Chart<'a, 'b>,
    position: SeriesLabelPosition,
    font_px: u32,
) -> Result<(), DrawFailure> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font(("sans-serif", font_px))
        .draw()
        .map_err(draw)
}

/// Draw a planar plan to `path` (written to a temporary file, then renamed).
pub fn plot_planar_plan(
    path: &Path,
    chain: &Chain<VgtModule>,
    grid: &Grid,
    obstacles: &CellSet,
    plan: &Plan<nalgebra::Isometry2<f64>>,
    title: &str,
) -> Result<(), PlotError> {
    write_svg(path, (800, 800), |root| {
        root.fill(&WHITE).map_err(draw)?;
        let l = grid.half_side_m;
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(-l..l, -l..l)
            .map_err(draw)?;
        chart
            .configure_mesh()
            .x_desc("x [m]")
            .y_desc("y [m]")
            .disable_mesh()
            .draw()
            .map_err(draw)?;
        let h = grid.cell_m;
        let obstacle_colour = RGBColor(200, 80, 60);
        let grey = RGBColor(170, 170, 170);
        chart
            .draw_series(obstacles.iter().map(|i| {
                let c = grid.cell_centre_m(i);
                Rectangle::new(
                    [
                        (c.x - 0.5 * h, c.z - 0.5 * h),
                        (c.x + 0.5 * h, c.z + 0.5 * h),
                    ],
                    obstacle_colour.filled(),
                )
            }))
            .map_err(draw)?
            .label("obstacle cells (grid)")
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 12, y + 5)], obstacle_colour.filled())
            });
        let n = plan.sequence.len();
        let (mut ends_labelled, mut between_labelled) = (false, n <= 2);
        for (k, code) in plan.sequence.iter().enumerate() {
            let end = k == 0 || k + 1 == n;
            let colour = if end { BLACK } else { grey };
            let series = chart
                .draw_series(
                    arm_segments(chain, code)
                        .into_iter()
                        .map(|s| PathElement::new(s, colour.stroke_width(1))),
                )
                .map_err(draw)?;
            let label = if end && !ends_labelled {
                ends_labelled = true;
                Some("start and final configuration")
            } else if !end && !between_labelled {
                between_labelled = true;
                Some("commanded configurations between")
            } else {
                None
            };
            if let Some(label) = label {
                series
                    .label(label)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
            }
        }
        if let (Some(a), Some(b)) = (plan.precision_frames.first(), plan.precision_frames.last()) {
            let (pa, pb) = (a.origin_m(), b.origin_m());
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(pa.x, pa.z), (pb.x, pb.z)],
                    6,
                    4,
                    BLUE.stroke_width(2),
                ))
                .map_err(draw)?
                .label("desired straight trajectory")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
            chart
                .draw_series([Circle::new((pa.x, pa.z), 5, BLACK.filled())])
                .map_err(draw)?
                .label("start end-frame")
                .legend(|(x, y)| Circle::new((x + 10, y), 5, BLACK.filled()));
            chart
                .draw_series([TriangleMarker::new((pb.x, pb.z), 7, BLUE.filled())])
                .map_err(draw)?
                .label("target end-frame")
                .legend(|(x, y)| TriangleMarker::new((x + 10, y), 7, BLUE.filled()));
        }
        let mut traced = Vec::new();
        for w in plan.sequence.windows(2) {
            if let Ok(frames) = crate::planner::metrics::traced_frames(chain, &w[0], &w[1], 30) {
                traced.extend(frames.iter().map(|f| {
                    let o = f.origin_m();
                    (o.x, o.z)
                }));
            }
        }
        chart
            .draw_series(LineSeries::new(traced, RED.stroke_width(2)))
            .map_err(draw)?
            .label("end-frame path at constant speed")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
        draw_legend(&mut chart, SeriesLabelPosition::LowerRight, 14)?;
        Ok(())
    })
}

/// Link segments of a planar configuration in the (x, y) plane.
fn arm_segments(chain: &Chain<VgtModule>, code: &Code) -> Vec<Vec<(f64, f64)>> {
    let mut base = nalgebra::Isometry2::identity();
    let mut out = Vec::new();
    for (k, m) in chain.modules.iter().enumerate() {
        let l = crate::kinematics::Module::state_lengths_m(m, code.state(k));
        if let Ok([a, b, c, d]) = m.nodes(l) {
            let p = |v: nalgebra::Vector2<f64>| {
                let q = base * nalgebra::Point2::from(v);
                (q.x, q.y)
            };
            out.push(vec![p(a), p(c), p(b)]);
            out.push(vec![p(a), p(d), p(c)]);
            out.push(vec![p(a), p(b)]);
        }
        base = base.compose(chain.top_from_base(k, code.state(k)));
    }
    out
}

/// The paper's Fig. 13 for one change: per cylinder (rows: modules, columns: cylinders)
/// the twin's length (blue) beside the constant-speed ideal (black).
pub fn plot_cylinders(
    path: &Path,
    run: &crate::twin::replay::TransitionRun,
) -> Result<(), PlotError> {
    write_svg(path, (1200, 940), |root| {
        root.fill(&WHITE).map_err(draw)?;
        let root = root
            .titled(
                &format!(
                    "Twin {} -> {} (stroke time {} s): cylinder length, twin (blue) vs constant speed (black)",
                    run.from, run.to, run.stroke_time_s
                ),
                ("sans-serif", 20),
            )
            .map_err(draw)?;
        let rows = run.cylinders.len().div_ceil(3).max(1);
        let panels = root.split_evenly((rows, 3));
        let t_max = run.times_s.last().copied().unwrap_or(1.0);
        for (i, c) in run.cylinders.iter().enumerate() {
            let (Some(len), Some(ideal)) = (run.lengths_m.get(i), run.ideal_m.get(i)) else {
                continue;
            };
            let lo = len
                .iter()
                .chain(ideal)
                .copied()
                .fold(f64::INFINITY, f64::min)
                - 0.005;
            let hi = len
                .iter()
                .chain(ideal)
                .copied()
                .fold(f64::NEG_INFINITY, f64::max)
                + 0.005;
            let mut chart = ChartBuilder::on(&panels[i])
                .caption(
                    format!(
                        "module {} cylinder {}: max dev {:.1}%",
                        c.module,
                        c.cylinder,
                        100.0 * c.max_dev
                    ),
                    ("sans-serif", 16),
                )
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(50)
                .build_cartesian_2d(0.0..t_max, lo..hi)
                .map_err(draw)?;
            chart
                .configure_mesh()
                .x_desc("t [s]")
                .y_desc("length [m]")
                .draw()
                .map_err(draw)?;
            chart
                .draw_series(LineSeries::new(
                    run.times_s.iter().copied().zip(ideal.iter().copied()),
                    BLACK.stroke_width(2),
                ))
                .map_err(draw)?
                .label("constant speed")
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2))
                });
            chart
                .draw_series(LineSeries::new(
                    run.times_s.iter().copied().zip(len.iter().copied()),
                    BLUE.stroke_width(2),
                ))
                .map_err(draw)?
                .label("twin")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
            // Extending cylinders rise, retracting ones fall: the legend goes where the
            // lines are not at the end of the run.
            let rising = ideal.last() > ideal.first();
            let corner = if rising {
                SeriesLabelPosition::LowerRight
            } else {
                SeriesLabelPosition::UpperRight
            };
            draw_legend(&mut chart, corner, 12)?;
        }
        Ok(())
    })
}

/// The paper's Fig. 15: error I (left) and error II (right) against the number of
/// precision frames, under the constant-speed assumption (dashed) and in the twin
/// (solid).
pub fn plot_trace_errors(
    path: &Path,
    rows: &[crate::twin::experiments::TraceRow],
) -> Result<(), PlotError> {
    let points: Vec<(usize, [f64; 4])> = rows
        .iter()
        .map(|r| {
            (
                r.precision_frames,
                [
                    r.constant_speed.error1.distance,
                    r.twin.error1.distance,
                    r.constant_speed.error2.distance,
                    r.twin.error2.distance,
                ],
            )
        })
        .collect();
    write_svg(path, (1000, 450), |root| {
        root.fill(&WHITE).map_err(draw)?;
        let root = root
            .titled(
                "Traced line: errors I and II, twin vs constant-speed assumption (Fig. 15)",
                ("sans-serif", 18),
            )
            .map_err(draw)?;
        let panels = root.split_evenly((1, 2));
        let x_max = points.iter().map(|p| p.0).max().unwrap_or(2) as f64 + 0.5;
        for (panel, (name, ideal_i, twin_i)) in panels
            .iter()
            .zip([("error I [mm]", 0usize, 1usize), ("error II [mm]", 2, 3)])
        {
            let y_max = points
                .iter()
                .flat_map(|p| [p.1[ideal_i], p.1[twin_i]])
                .fold(0.0, f64::max)
                * 1e3
                * 1.6
                + 1e-6;
            let mut chart = ChartBuilder::on(panel)
                .caption(name, ("sans-serif", 18))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(55)
                .build_cartesian_2d(1.5..x_max, 0.0..y_max)
                .map_err(draw)?;
            chart
                .configure_mesh()
                .x_desc("precision frames")
                .y_desc(name)
                .x_labels(x_max as usize + 1)
                .x_label_formatter(&|x| format!("{x:.0}"))
                .draw()
                .map_err(draw)?;
            let ideal: Vec<(f64, f64)> = points
                .iter()
                .map(|p| (p.0 as f64, p.1[ideal_i] * 1e3))
                .collect();
            let twin: Vec<(f64, f64)> = points
                .iter()
                .map(|p| (p.0 as f64, p.1[twin_i] * 1e3))
                .collect();
            chart
                .draw_series(DashedLineSeries::new(
                    ideal.clone(),
                    6,
                    4,
                    BLACK.stroke_width(2),
                ))
                .map_err(draw)?
                .label("constant speed")
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2))
                });
            chart
                .draw_series(LineSeries::new(twin.clone(), BLUE.stroke_width(2)))
                .map_err(draw)?
                .label("twin")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
            chart
                .draw_series(twin.iter().map(|p| Circle::new(*p, 4, BLUE.filled())))
                .map_err(draw)?;
            chart
                .draw_series(ideal.iter().map(|p| Circle::new(*p, 4, BLACK.filled())))
                .map_err(draw)?;
            // The y range leaves the top third free for the legend.
            draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 12)?;
        }
        Ok(())
    })
}

/// Fig. 8 or 9: per case (rows) error I and II and the mean time (columns) against the
/// swept setting.
pub fn plot_figure(
    path: &Path,
    points: &[crate::planner::experiments::FigPoint],
    xname: &str,
    title: &str,
) -> Result<(), PlotError> {
    write_svg(path, (1000, 740), |root| {
        root.fill(&WHITE).map_err(draw)?;
        let root = root.titled(title, ("sans-serif", 20)).map_err(draw)?;
        let panels = root.split_evenly((2, 2));
        for (row, case) in ["2d_crosses", "3d_crosses"].iter().enumerate() {
            let pts: Vec<_> = points.iter().filter(|p| p.case == *case).collect();
            let x_max = pts.iter().map(|p| p.x).max().unwrap_or(1) as f64;
            for (col, (label, value)) in [("error [m + w rad]", 0usize), ("mean time [ms]", 1)]
                .iter()
                .enumerate()
            {
                let series: Vec<Vec<(f64, f64)>> = if *value == 0 {
                    vec![
                        pts.iter().map(|p| (p.x as f64, p.error1)).collect(),
                        pts.iter().map(|p| (p.x as f64, p.error2)).collect(),
                    ]
                } else {
                    vec![pts.iter().map(|p| (p.x as f64, p.mean_ms)).collect()]
                };
                // The top third stays free for the legend.
                let y_max = series.iter().flatten().map(|p| p.1).fold(0.0, f64::max) * 1.6 + 1e-9;
                let area = &panels[row * 2 + col];
                let mut chart = ChartBuilder::on(area)
                    .caption(format!("{case}: {label}"), ("sans-serif", 18))
                    .margin(10)
                    .x_label_area_size(35)
                    .y_label_area_size(60)
                    .build_cartesian_2d(0.0..x_max + 1.0, 0.0..y_max)
                    .map_err(draw)?;
                chart
                    .configure_mesh()
                    .x_desc(xname)
                    .y_desc(*label)
                    .x_labels(x_max as usize + 2)
                    .x_label_formatter(&|x| format!("{x:.0}"))
                    .draw()
                    .map_err(draw)?;
                let colours = [BLUE, RED];
                let names = if *value == 0 {
                    vec!["error I", "error II"]
                } else {
                    vec!["RFC"]
                };
                for (k, s) in series.iter().enumerate() {
                    let colour = colours[k % 2];
                    chart
                        .draw_series(LineSeries::new(s.clone(), colour.stroke_width(2)))
                        .map_err(draw)?
                        .label(names[k])
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
                    chart
                        .draw_series(s.iter().map(|p| Circle::new(*p, 3, colour.filled())))
                        .map_err(draw)?;
                }
                draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 12)?;
            }
        }
        Ok(())
    })
}

/// One case and method of the dynamics plot: its label, colour and plans (problem,
/// deviation in mm, collides under dynamics).
/// Name, colour, hollow (the dynamic checker's plans), points (problem, mm, collides).
type DeviationGroup = (String, RGBColor, bool, Vec<(f64, f64, bool)>);

/// `dahm bench dynamics`: every plan's largest module-frame distance from the
/// constant-speed motion at the same time (mm), per case and method, plans in index
/// order; a plan whose executed motion collides is drawn as a cross.
pub fn plot_dynamics(
    path: &Path,
    study: &crate::twin::experiments::DynamicsStudy,
) -> Result<(), PlotError> {
    use crate::planner::Method;
    let groups: Vec<DeviationGroup> = crate::twin::experiments::DYNAMICS_CASES
        .iter()
        .flat_map(|case| [(case, Method::Rfc), (case, Method::Ga)])
        .zip([
            BLUE,
            RGBColor(0, 150, 200),
            RED,
            RGBColor(230, 120, 0),
            RGBColor(0, 140, 60),
            RGBColor(150, 60, 190),
        ])
        .flat_map(|(group, colour)| {
            ["constant_speed", "dynamic"].map(move |checker| (group, colour, checker))
        })
        .filter_map(|((case, method), colour, checker)| {
            let points: Vec<(f64, f64, bool)> = study
                .records
                .iter()
                .filter(|r| {
                    r.case == case.name()
                        && r.method == method
                        && r.checker == checker
                        && r.dynamics_weight == 0.0
                })
                .map(|r| {
                    (
                        r.index as f64,
                        r.max_deviation_at_time_m * 1e3,
                        r.collides_under_dynamics,
                    )
                })
                .collect();
            let dynamic = checker == "dynamic";
            let name = if dynamic {
                format!("{} {method:?}, dynamic checker", case.name())
            } else {
                format!("{} {method:?}", case.name())
            };
            (!points.is_empty()).then_some((name, colour, dynamic, points))
        })
        .collect();
    let x_max = study.problems.max(1) as f64;
    let y_max = groups
        .iter()
        .flat_map(|g| g.3.iter().map(|p| p.1))
        .fold(1.0, f64::max)
        * 1.35;
    write_svg(path, (1000, 520), |root| {
        root.fill(&WHITE).map_err(draw)?;
        let mut chart = ChartBuilder::on(root)
            .caption(
                "Largest module-frame distance from the constant-speed motion, per plan (x: collides under dynamics; hollow: planned with the dynamic checker)",
                ("sans-serif", 14),
            )
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(-0.5..x_max - 0.5, 0.0..y_max)
            .map_err(draw)?;
        chart
            .configure_mesh()
            .x_desc(format!("problem; commanded {}", study.commanding))
            .y_desc("max deviation at the same time [mm]")
            .draw()
            .map_err(draw)?;
        for (name, colour, hollow, points) in &groups {
            let colour = *colour;
            let style = if *hollow {
                colour.stroke_width(2)
            } else {
                colour.filled()
            };
            chart
                .draw_series(
                    points
                        .iter()
                        .filter(|p| !p.2)
                        .map(|p| Circle::new((p.0, p.1), 4, style)),
                )
                .map_err(draw)?
                .label(name.as_str())
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, style));
            chart
                .draw_series(
                    points
                        .iter()
                        .filter(|p| p.2)
                        .map(|p| Cross::new((p.0, p.1), 4, colour.stroke_width(2))),
                )
                .map_err(draw)?;
            if *hollow {
                chart
                    .draw_series(
                        points
                            .iter()
                            .filter(|p| p.2)
                            .map(|p| Circle::new((p.0, p.1), 7, colour.stroke_width(1))),
                    )
                    .map_err(draw)?;
            }
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 12)
    })
}

/// `dahm bench dynamics --replot A.json --versus B.json`: every plan's largest
/// module-frame distance from the constant-speed path (regardless of time, mm) in two
/// studies of the same plans (say, valves at the command and tracking), plan by plan
/// along the x axis (cases and methods in the studies' order), a line from A's to B's; a
/// plan whose executed motion collides is drawn as a cross. The studies' records must
/// match (case, method, checker, weight, index); the caller checks.
pub fn plot_dynamics_versus(
    path: &Path,
    a: (&str, &crate::twin::experiments::DynamicsStudy),
    b: (&str, &crate::twin::experiments::DynamicsStudy),
) -> Result<(), PlotError> {
    let mm = |r: &crate::twin::experiments::DynamicsRecord| r.max_deviation_from_path_m * 1e3;
    let pairs: Vec<_> = a.1.records.iter().zip(&b.1.records).collect();
    let y_max = pairs
        .iter()
        .flat_map(|(x, y)| [mm(x), mm(y)])
        .fold(1.0, f64::max)
        * 1.3;
    let n = pairs.len().max(1) as f64;
    let colour_of = |case: &str| match case {
        "3d_crosses" => BLUE,
        "3d_free" => RED,
        _ => RGBColor(0, 140, 60),
    };
    write_svg(path, (1000, 520), |root| {
        root.fill(&WHITE).map_err(draw)?;
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "Largest module-frame distance from the constant-speed path, per plan: {} (hollow) -> {} (filled); x: collides under dynamics",
                    a.0, b.0
                ),
                ("sans-serif", 14),
            )
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(-0.5..n - 0.5, 0.0..y_max)
            .map_err(draw)?;
        chart
            .configure_mesh()
            .x_desc("plan (by case and method, problems in order): blue crosses, red obstacle-free, green scattered boxes")
            .y_desc("max deviation from the path [mm]")
            .draw()
            .map_err(draw)?;
        for (i, (x, y)) in pairs.iter().enumerate() {
            let (i, colour) = (i as f64, colour_of(&x.case));
            chart
                .draw_series(LineSeries::new(
                    [(i, mm(x)), (i, mm(y))],
                    colour.mix(0.4).stroke_width(1),
                ))
                .map_err(draw)?;
            for (r, filled) in [(x, false), (y, true)] {
                let style = if filled {
                    colour.filled()
                } else {
                    colour.stroke_width(2)
                };
                if r.collides_under_dynamics {
                    chart
                        .draw_series([Cross::new((i, mm(r)), 5, colour.stroke_width(2))])
                        .map_err(draw)?;
                } else {
                    chart
                        .draw_series([Circle::new((i, mm(r)), 4, style)])
                        .map_err(draw)?;
                }
            }
        }
        Ok(())
    })
}
