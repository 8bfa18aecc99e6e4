//! The box of plants a robust tube is proved for: around the controller's design, by
//! relative half-width, or spanned by a sweep plan's uniform variations.

use kernel_api::Interval;
use serde::Serialize;
use sim::Scenario;

use crate::VerifyError;

/// One parameter's range in the box.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ParameterRange {
    /// Name (the model's `[identified]` list).
    pub name: String,
    /// The value the controller was designed with.
    pub design: f64,
    /// Smallest plant value in the box.
    pub lo: f64,
    /// Largest plant value in the box.
    pub hi: f64,
}

/// A box of plants around the controller's design: every parameter of the kernels'
/// parameter vector within `[lo, hi]`, independently.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ParameterBox {
    /// How the box was declared, in words.
    pub description: String,
    /// Every parameter, in the kernels' order.
    pub parameters: Vec<ParameterRange>,
}

impl ParameterBox {
    /// The parameters named in `names` (every identified parameter when empty) within
    /// `±relative·|Θ_d,i|` of the scenario's design values; the others exactly at them.
    pub fn relative(
        s: &Scenario,
        names: &[String],
        relative: f64,
    ) -> Result<ParameterBox, VerifyError> {
        if !(relative.is_finite() && relative >= 0.0) {
            return Err(VerifyError::Unsupported(format!(
                "the mismatch box needs a relative half-width ≥ 0, not {relative}"
            )));
        }
        let all = &s.model().layout().theta_names;
        for n in names {
            if !all.contains(n) {
                return Err(VerifyError::Unsupported(format!(
                    "parameter `{n}` of the mismatch box is not one of model `{}`'s identified parameters ({})",
                    s.model().name(),
                    all.join(", ")
                )));
            }
        }
        let design = s.theta_design();
        let parameters = all
            .iter()
            .zip(&design)
            .map(|(name, &d)| {
                let r = if names.is_empty() || names.contains(name) {
                    relative * d.abs()
                } else {
                    0.0
                };
                ParameterRange {
                    name: name.clone(),
                    design: d,
                    lo: (d - r).next_down().min(d),
                    hi: (d + r).next_up().max(d),
                }
            })
            .collect();
        let which = if names.is_empty() {
            "every identified parameter".to_string()
        } else {
            names.join(", ")
        };
        Ok(ParameterBox {
            description: format!(
                "{which} of the plant within ±{} % of the controller's design value",
                sim::output::human(100.0 * relative)
            ),
            parameters,
        })
    }

    /// The box a sweep plan's bounded variations span: every plant parameter and current
    /// component it varies uniformly, within its half-width of the base scenario's value,
    /// and what else the plan varies, which the box does not cover (initial states,
    /// actuator limits: their columns; a gain grid). A parameter drawn from a normal
    /// distribution has no box: refused, named.
    pub fn from_plan(plan: &sweep::Plan) -> Result<(ParameterBox, Vec<String>), VerifyError> {
        let s = plan.base();
        let names = &s.model().layout().theta_names;
        let design = s.theta_design();
        let mut lo = design.clone();
        let mut hi = design.clone();
        let mut varied = Vec::new();
        let mut uncovered = Vec::new();
        for v in &plan.varied {
            let Some(name) = box_parameter(v) else {
                uncovered.push(format!("`{}`", v.column));
                continue;
            };
            let Some(w) = v.uniform_half_width() else {
                return Err(VerifyError::Unsupported(format!(
                    "{}: `{}` is drawn from a normal distribution, so no box holds every draw: use `distribution = \"uniform\"` to certify it",
                    plan.file, v.column
                )));
            };
            let Some(i) = names.iter().position(|n| *n == name) else {
                return Err(VerifyError::Unsupported(format!(
                    "{}: `{}` is not one of model `{}`'s identified parameters, which the box is on",
                    plan.file,
                    v.column,
                    s.model().name()
                )));
            };
            lo[i] = lo[i].min((v.base - w).next_down());
            hi[i] = hi[i].max((v.base + w).next_up());
            varied.push(name);
        }
        if !plan.grid.is_empty() {
            uncovered.push(format!("a grid of {} gain settings", plan.grid_points()));
        }
        let parameters = names
            .iter()
            .zip(&design)
            .enumerate()
            .map(|(i, (name, &d))| ParameterRange {
                name: name.clone(),
                design: d,
                lo: lo[i],
                hi: hi[i],
            })
            .collect();
        Ok((
            ParameterBox {
                description: format!(
                    "the uniform variations of plan `{}` ({})",
                    plan.name,
                    if varied.is_empty() {
                        "none".to_string()
                    } else {
                        varied.join(", ")
                    }
                ),
                parameters,
            },
            uncovered,
        ))
    }

    /// Whether a plant's Θ (the kernels' order) lies in the box.
    pub fn contains(&self, theta: &[f64]) -> bool {
        theta.len() == self.parameters.len()
            && theta
                .iter()
                .zip(&self.parameters)
                .all(|(t, p)| p.lo <= *t && *t <= p.hi)
    }

    /// The plant's Θ as intervals.
    pub(super) fn plant(&self) -> Vec<Interval> {
        self.parameters
            .iter()
            .map(|p| Interval::new(p.lo, p.hi))
            .collect()
    }

    /// `Θ_d − Θ` over the box, outward rounded.
    pub(super) fn mismatch(&self) -> Vec<Interval> {
        self.parameters
            .iter()
            .map(|p| Interval::point(p.design) - Interval::new(p.lo, p.hi))
            .collect()
    }
}

/// The parameter of the box a plan's variation moves: a plant parameter by name, or the
/// current component `disturbance[i]` as `tc{i+1}` (eq 20); `None` for anything else.
pub(super) fn box_parameter(v: &sweep::plan::Varied) -> Option<String> {
    match (v.plant_parameter(), v.disturbance_component()) {
        (Some(n), _) => Some(n.to_string()),
        (None, Some(i)) => Some(format!("tc{}", i + 1)),
        (None, None) => None,
    }
}
