//! A proved robust tube read back from a `certificate.json`, and a merged sweep's samples
//! checked against it.

use crate::VerifyError;

/// A proved robust tube read back from a `certificate.json`: what a sweep's samples are
/// checked against (`auv sweep merge DIR --tube CERT`).
#[derive(Clone, Debug, PartialEq)]
pub struct TubeClaim {
    /// The certificate file.
    pub file: String,
    /// The box: `(name, lo, hi)` per parameter.
    pub parameters: Vec<(String, f64, f64)>,
    /// The proved `|p − p_d|` bound on `[from_time, horizon]`.
    pub position_error_bound: f64,
    /// Start of its window.
    pub from_time: f64,
    /// The box in words.
    pub description: String,
    /// `[n̄_η; n̄_v]`: the measurement-noise bound the tube holds under (`None`: the tube
    /// is for exact measurements).
    pub noise_bound: Option<[f64; 12]>,
}

/// A sweep's samples against a [`TubeClaim`].
#[derive(Clone, Debug, PartialEq)]
pub struct SweepAgainstTube {
    /// The claim.
    pub claim: TubeClaim,
    /// Samples that reached the end.
    pub finished: usize,
    /// Of those, the ones whose plant lies in the box (and that vary nothing else).
    pub in_box: usize,
    /// Largest position error on the window among them: `(sample, error)`.
    pub worst: Option<(i64, f64)>,
    /// Samples in the box above the bound (each an inconsistency).
    pub exceeded: Vec<(i64, f64)>,
    /// The largest position error on the window of every covered sample.
    pub covered_errors: Vec<f64>,
    /// Why no sample is covered, when none is (the plan varies what the box does not).
    pub uncovered: Option<String>,
}

impl TubeClaim {
    /// Read the `robust_tube` of a `certificate.json` (`file` names it in errors); refused
    /// unless it is proved.
    pub fn from_certificate(text: &str, file: &str) -> Result<TubeClaim, VerifyError> {
        let bad = |what: &str| VerifyError::Unsupported(format!("{file}: {what}"));
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| bad(&format!("not JSON: {e}")))?;
        let t = v
            .get("robust_tube")
            .ok_or_else(|| bad("no `robust_tube` (certify with --mismatch or --plan)"))?;
        if t["status"] != "proved" {
            return Err(bad(&format!("its robust tube is {}", t["status"])));
        }
        let num = |x: &serde_json::Value, field: &str| {
            x[field]
                .as_f64()
                .ok_or_else(|| bad(&format!("`robust_tube.{field}` is not a number")))
        };
        let parameters = t["box"]["parameters"]
            .as_array()
            .ok_or_else(|| bad("`robust_tube.box.parameters` is missing"))?
            .iter()
            .map(|p| {
                let name = p["name"].as_str().unwrap_or_default().to_string();
                Ok((name, num(p, "lo")?, num(p, "hi")?))
            })
            .collect::<Result<_, VerifyError>>()?;
        let noise_bound = match t["disturbance"].get("sensor_noise") {
            Some(n) if !n.is_null() => {
                let part = |key: &str| -> Result<Vec<f64>, VerifyError> {
                    let v: Option<Vec<f64>> = n[key]
                        .as_array()
                        .map(|a| a.iter().filter_map(serde_json::Value::as_f64).collect());
                    v.filter(|v| v.len() == 6).ok_or_else(|| {
                        bad(&format!(
                            "`robust_tube.disturbance.sensor_noise.{key}` is not 6 numbers"
                        ))
                    })
                };
                let (eta, nu) = (part("eta")?, part("nu")?);
                Some(std::array::from_fn(
                    |i| if i < 6 { eta[i] } else { nu[i - 6] },
                ))
            }
            _ => None,
        };
        Ok(TubeClaim {
            file: file.to_string(),
            noise_bound,
            parameters,
            position_error_bound: num(t, "position_error_bound")?,
            from_time: num(t, "from_time")?,
            description: t["box"]["description"].as_str().unwrap_or_default().into(),
        })
    }

    /// Check a merged sweep: a sample is covered when every drawn plant parameter and
    /// current component lies in the box and the plan varies nothing else (initial states,
    /// limits, gains); each covered sample's largest position error on the window must
    /// stay within the bound.
    pub fn check_sweep(&self, plan: &sweep::Plan, table: &sweep::Table) -> SweepAgainstTube {
        let mut out = self.against(plan);
        self.check_rows(&mut out, plan, table);
        out
    }

    /// [`TubeClaim::check_sweep`] on a merged `sweep.parquet`, read a row group at a time.
    pub fn check_sweep_file(
        &self,
        plan: &sweep::Plan,
        file: &sweep::ParquetFile,
    ) -> Result<SweepAgainstTube, sweep::table::TableError> {
        let mut out = self.against(plan);
        for g in 0..file.groups() {
            self.check_rows(&mut out, plan, &file.group(g)?);
        }
        Ok(out)
    }

    /// The check before any row: what the plan varies that the tube does not cover.
    fn against(&self, plan: &sweep::Plan) -> SweepAgainstTube {
        let mut out = SweepAgainstTube {
            claim: self.clone(),
            finished: 0,
            in_box: 0,
            worst: None,
            exceeded: Vec::new(),
            covered_errors: Vec::new(),
            uncovered: None,
        };
        let other: Vec<&str> = plan
            .varied
            .iter()
            .filter(|v| super::parameter_box::box_parameter(v).is_none())
            .map(|v| v.column.as_str())
            .collect();
        if !other.is_empty() || !plan.grid.is_empty() {
            out.uncovered = Some(format!(
                "the plan varies {}{}, which the tube (for the base's initial state and gains) does not cover",
                other.join(", "),
                if plan.grid.is_empty() {
                    ""
                } else {
                    " and a gain grid"
                }
            ));
        }
        if let (Some(_), None) = (plan.base().sensor_noise(), self.noise_bound) {
            out.uncovered = Some(
                "the plan's samples have sensor noise, which the tube (for exact measurements) does not bound"
                    .into(),
            );
        }
        if (plan.base().settle_time() - self.from_time).abs() > 1e-12 {
            out.uncovered = Some(format!(
                "the sweep judges errors from t = {} s, the tube from t = {} s",
                plan.base().settle_time(),
                self.from_time
            ));
        }
        out
    }

    /// Add the rows of `table` (a merged table or one row group of it) to `out`.
    fn check_rows(&self, out: &mut SweepAgainstTube, plan: &sweep::Plan, table: &sweep::Table) {
        let samples = table.i64s("sample").unwrap_or_default();
        let errors = table.f64s("max_position_error").unwrap_or_default();
        for (row, (&sample, error)) in samples.iter().zip(errors).enumerate() {
            let (Some(sample), Some(error)) = (sample, *error) else {
                continue;
            };
            out.finished += 1;
            if out.uncovered.is_some()
                || !self.row_in_box(plan, table, row)
                || !self.noise_within(plan, table, row)
            {
                continue;
            }
            out.in_box += 1;
            out.covered_errors.push(error);
            if out.worst.is_none_or(|(_, w)| error > w) {
                out.worst = Some((sample, error));
            }
            if error > self.position_error_bound {
                out.exceeded.push((sample, error));
            }
        }
    }

    /// Whether the sample's own noise (its seeded sequence) stays within the tube's bound
    /// (true without noise).
    fn noise_within(&self, plan: &sweep::Plan, table: &sweep::Table, row: usize) -> bool {
        let (Some(spec), Some(bound)) = (plan.base().sensor_noise(), self.noise_bound) else {
            return true;
        };
        let Some(seed) = table
            .i64s("noise_seed")
            .and_then(|c| c.get(row).copied().flatten())
        else {
            return false;
        };
        let spec = sim::scenario::SensorNoise {
            seed: seed as u64,
            ..spec.clone()
        };
        super::noise::first_beyond(&spec, plan.base().duration(), &bound).is_none()
    }

    fn row_in_box(&self, plan: &sweep::Plan, table: &sweep::Table, row: usize) -> bool {
        plan.varied.iter().all(|v| {
            let Some(name) = super::parameter_box::box_parameter(v) else {
                return false;
            };
            let value = table
                .f64s(&v.column)
                .and_then(|c| c.get(row).copied().flatten());
            let range = self.parameters.iter().find(|(n, _, _)| *n == name);
            matches!((value, range), (Some(x), Some((_, lo, hi))) if *lo <= x && x <= *hi)
        })
    }
}

impl SweepAgainstTube {
    /// The `## Against the robust tube` section of `sweep.md`.
    pub fn markdown(&self) -> String {
        format!("\n## Against the robust tube\n\n{}", self.summary())
    }

    /// The section's text: the claim, the covered samples, the worst of them against the
    /// bound, and every exceedance.
    pub fn summary(&self) -> String {
        let c = &self.claim;
        let mut m = format!(
            "`{}` proves |p − p_d| ≤ {} m from t = {} s for every plant of its box ({}).\n\n",
            c.file,
            sim::output::human(c.position_error_bound),
            sim::output::human(c.from_time),
            c.description
        );
        if let Some(why) = &self.uncovered {
            m.push_str(&format!("No sample is covered: {why}.\n"));
            return m;
        }
        m.push_str(&format!(
            "{} of the {} samples that reached the end lie in the box.",
            self.in_box, self.finished
        ));
        if let Some((k, w)) = self.worst {
            m.push_str(&format!(
                " Their largest position error on the window is {} m (sample {k}): the proved bound is {:.2}× it.",
                sim::output::human(w),
                c.position_error_bound / w.max(f64::MIN_POSITIVE)
            ));
        }
        if self.exceeded.is_empty() {
            m.push_str(" None exceeds the bound.\n");
        } else {
            m.push_str(&format!(
                "\n\n**Inconsistent:** {} sample(s) in the box exceed the proved bound: {}.\n",
                self.exceeded.len(),
                self.exceeded
                    .iter()
                    .map(|(k, e)| format!("sample {k} ({} m)", sim::output::human(*e)))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        m
    }
}
