//! The `--axis NAME[:controller=C,case=N]` flag of `spoolbench run`, `sim` and `demo`: one axis of
//! the valve (`hp`, `lp`) with its controller and case, the rest from the command's own flags.

use daemon::scenario::ScenarioAxis;

/// Parses one `--axis` value; the error names the part that is wrong.
pub fn parse_axis(text: &str) -> Result<ScenarioAxis, String> {
    let (name, rest) = text.split_once(':').unwrap_or((text, ""));
    let mut axis = ScenarioAxis {
        name: Some(name.to_owned()),
        ..ScenarioAxis::default()
    };
    for part in rest.split(',').filter(|p| !p.is_empty()) {
        let (key, value) = part
            .split_once('=')
            .ok_or_else(|| format!("--axis {text}: {part:?} is not key=value"))?;
        match key {
            "controller" => axis.controller = Some(value.to_owned()),
            "case" => {
                axis.case = Some(value.parse().map_err(|_| {
                    format!("--axis {text}: case {value:?} is not a case number 1-4")
                })?)
            }
            _ => {
                return Err(format!(
                    "--axis {text}: unknown key {key:?} (controller, case; a plan or the API \
                     body also takes stimulus and params)"
                ))
            }
        }
    }
    Ok(axis)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_axis_flag_names_the_axis_its_controller_and_case() {
        let a = parse_axis("lp:controller=C1,case=1").unwrap();
        assert_eq!(
            (a.name.as_deref(), a.controller.as_deref(), a.case),
            (Some("lp"), Some("C1"), Some(1))
        );
        let a = parse_axis("hp").unwrap();
        assert_eq!(
            (a.name.as_deref(), a.controller, a.case),
            (Some("hp"), None, None)
        );
        assert!(parse_axis("hp:gain=2").unwrap_err().contains("gain"));
        assert!(parse_axis("hp:case=x").unwrap_err().contains("case"));
        assert!(parse_axis("hp:case").unwrap_err().contains("key=value"));
    }
}
