//! One further axis of a multi-axis run as the core is told it (`--axis-spec`, axes 1..): its
//! controller, its reference (case or stimulus) and the nominal valve its controller is designed
//! for. Axis 0 is the core's own `--controller`/`--case`/`--stimulus`/`--params`.

use controllers::ControllerKind;
use reference::{Case, StimulusSpec};
use serde::{Deserialize, Serialize};
use valve_model::ValveParams;

/// Axis k >= 1 of a run (what axis 0 takes from the core's plain flags).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisArgs {
    pub controller: ControllerKind,
    pub case: Case,
    /// A characterisation stimulus as this axis's reference instead of its case.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stimulus: Option<StimulusSpec>,
    /// The nominal valve this axis's controller is designed for (default: Table 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub params: Option<ValveParams>,
}

impl AxisArgs {
    /// The nominal valve: `params`, else Table 2 (the paper's, for each spool).
    pub fn nominal_params(&self) -> ValveParams {
        self.params.unwrap_or(ValveParams::TABLE_2)
    }
}

/// `--axis-spec`'s parser: an [`AxisArgs`] in JSON.
pub fn parse_axis_args(text: &str) -> Result<AxisArgs, String> {
    serde_json::from_str(text).map_err(|e| format!("not an axis spec (JSON): {e}"))
}

/// `--params`'s parser: a `ValveParams` in JSON, checked.
pub fn parse_params(text: &str) -> Result<ValveParams, String> {
    let p: ValveParams =
        serde_json::from_str(text).map_err(|e| format!("not valve parameters (JSON): {e}"))?;
    p.validate().map_err(|e| e.to_string())?;
    Ok(p)
}
