//! The JSON Schemas of the study's outputs: `results.json`
//! ([`results_schema`]), `ablation.json` ([`ablation_schema`]), `spread.json` ([`spread_schema`]), the soft arm's `softarm.json`
//! (`softarm_study_schema`, feature `softarm`) and one run's outcome (`planner-app run --json`,
//! [`run_outcome_schema`]). Published in `docs/schemas/`.
//!
//! serde_json writes a NaN (a figure with nothing to measure: the mean
//! over no successes, the clearance of an unjudged run) as `null`, so every
//! number in these schemas may also be `null`.

use schemars::Schema;
use serde_json::Value;

/// The schema of `results.json` ([`crate::paper::Study`]).
pub fn results_schema() -> Schema {
    nullable_numbers(schemars::schema_for!(crate::paper::Study))
}

/// The schema of `ablation.json` ([`crate::ablation::Ablation`]).
pub fn ablation_schema() -> Schema {
    nullable_numbers(schemars::schema_for!(crate::ablation::Ablation))
}

/// The schema of `spread.json` ([`crate::spread::Spread`]).
pub fn spread_schema() -> Schema {
    nullable_numbers(schemars::schema_for!(crate::spread::Spread))
}

/// The schema of the soft arm's study, `softarm.json`
/// ([`crate::softarm_study::SoftArmStudy`]).
#[cfg(feature = "softarm")]
pub fn softarm_study_schema() -> Schema {
    nullable_numbers(schemars::schema_for!(crate::softarm_study::SoftArmStudy))
}

/// The schema of a run's outcome ([`crate::sim_run::RunOutcome`]).
pub fn run_outcome_schema() -> Schema {
    nullable_numbers(schemars::schema_for!(crate::sim_run::RunOutcome))
}

/// Every `"type": "number"` becomes `["number", "null"]`.
fn nullable_numbers(schema: Schema) -> Schema {
    fn walk(v: &mut Value) {
        match v {
            Value::Object(map) => {
                if let Some(t) = map.get_mut("type") {
                    match t {
                        Value::String(s) if s == "number" => {
                            *t = serde_json::json!(["number", "null"]);
                        }
                        Value::Array(a)
                            if a.iter().any(|x| x == "number")
                                && !a.iter().any(|x| x == "null") =>
                        {
                            a.push(Value::String("null".into()));
                        }
                        _ => {}
                    }
                }
                map.values_mut().for_each(walk);
            }
            Value::Array(a) => a.iter_mut().for_each(walk),
            _ => {}
        }
    }
    let mut v = schema.to_value();
    walk(&mut v);
    Schema::try_from(v).unwrap_or_else(|_| schemars::json_schema!(true))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_number_may_be_null() {
        let text = serde_json::to_string(&results_schema()).expect("serialises");
        assert!(!text.contains(r#""type":"number""#), "{text}");
        assert!(text.contains(r#"["number","null"]"#));
        let run = serde_json::to_string(&run_outcome_schema()).expect("serialises");
        assert!(run.contains("min_clearance_m") && run.contains("final_qdot_rad_s"));
    }
}
