//! Each vehicle's airframe: `[aircraft]` for every vehicle, `[[aircraft.vehicle]]` for the ones
//! that are another airframe (a named model, some of its keys replaced) and `mismatch` for how a
//! plant differs from the model its autopilot and the MPC are designed from.

use super::raw::{AircraftModel, RawAircraft, RawMismatch};
use super::{Ctx, Problem, Result};
use crate::aircraft::{AircraftParams, Airframe, Mismatch, ParamsError};
use serde::Deserialize;
use toml::Value;

/// The smallest and largest mismatch factor: a plant further from its model is another
/// aircraft, given as its own parameters.
pub const MISMATCH_RANGE: (f64, f64) = (0.5, 2.0);

/// Keys that describe the world the aircraft fly in, the same for every vehicle.
const WORLD_KEYS: [&str; 2] = ["gravity_mps2", "air_density_kgm3"];

/// `[aircraft]`'s own parameters: the airframe of every vehicle that does not say otherwise.
pub(super) fn base(cx: &Ctx<'_>, raw: &RawAircraft) -> Result<AircraftParams> {
    let params = match (raw.model, &raw.params) {
        (_, Some(params)) => params.clone(),
        (AircraftModel::Aerosonde, None) => AircraftParams::aerosonde(),
    };
    validated(cx, "aircraft.params", params)
}

/// The airframe of each of `count` vehicles, in vehicle order.
pub(super) fn airframes(
    cx: &Ctx<'_>,
    raw: &RawAircraft,
    base: &AircraftParams,
    count: usize,
) -> Result<Vec<Airframe>> {
    let every = mismatch(cx, "aircraft.mismatch", raw.mismatch)?;
    let mut frames: Vec<Option<(usize, AircraftParams, Mismatch)>> = vec![None; count];
    for (k, v) in raw.vehicle.iter().enumerate() {
        let field = format!("aircraft.vehicle[{k}]");
        let index_field = format!("{field}.index");
        let Some(slot) = frames.get_mut(v.index) else {
            return Err(cx.err(
                &index_field,
                Problem::CountOutOfRange {
                    value: v.index,
                    min: 0,
                    max: count - 1,
                    why: " (vehicles are numbered from 0 below vehicles.count)".into(),
                },
            ));
        };
        if let Some((earlier, _, _)) = slot {
            return Err(cx.err(
                &index_field,
                Problem::VehicleNamedTwice { earlier: *earlier },
            ));
        }
        let start = match v.model {
            Some(AircraftModel::Aerosonde) => AircraftParams::aerosonde(),
            None => base.clone(),
        };
        let params_field = format!("{field}.params");
        let model = match &v.params {
            Some(keys) => {
                for world in WORLD_KEYS {
                    if keys.contains_key(world) {
                        return Err(cx.err(&format!("{params_field}.{world}"), Problem::WorldKey));
                    }
                }
                replaced(cx, &params_field, &start, keys)?
            }
            None => start,
        };
        let model = validated(cx, &params_field, model)?;
        let off = match v.mismatch {
            Some(m) => mismatch(cx, &format!("{field}.mismatch"), Some(m))?,
            None => every,
        };
        *slot = Some((k, model, off));
    }
    Ok(frames
        .into_iter()
        .map(|frame| match frame {
            Some((_, model, off)) => Airframe::new(model, off),
            None => Airframe::new(base.clone(), every),
        })
        .collect())
}

/// `params`, checked once; an error names the key under `field`.
fn validated(cx: &Ctx<'_>, field: &str, params: AircraftParams) -> Result<AircraftParams> {
    params.validate().map_err(|e| {
        let key = match &e {
            ParamsError::NotFinite(name) | ParamsError::NotPositive { name, .. } => *name,
            ParamsError::InertiaNotPositiveDefinite { .. } => "jxz_kgm2",
        };
        cx.err(&format!("{field}.{key}"), Problem::Aircraft(e))
    })?;
    Ok(params)
}

fn mismatch(cx: &Ctx<'_>, field: &str, raw: Option<RawMismatch>) -> Result<Mismatch> {
    let Some(raw) = raw else {
        return Ok(Mismatch::NONE);
    };
    let (lo, hi) = MISMATCH_RANGE;
    let factor = |key: &str, value: f64| -> Result<f64> {
        let key = format!("{field}.{key}");
        let value = cx.positive(&key, value)?;
        if (lo..=hi).contains(&value) {
            Ok(value)
        } else {
            Err(cx.err(
                &key,
                Problem::OutOfRange {
                    value,
                    allowed: format!(
                        "in [{lo}, {hi}]: a plant further from its model is another aircraft \
                         (give it its own params)"
                    ),
                },
            ))
        }
    };
    Ok(Mismatch {
        mass: factor("mass", raw.mass)?,
        thrust: factor("thrust", raw.thrust)?,
    })
}

/// `start` with the keys of `keys` replaced (tables nested as in `aircraft.params`).
fn replaced(
    cx: &Ctx<'_>,
    field: &str,
    start: &AircraftParams,
    keys: &toml::Table,
) -> Result<AircraftParams> {
    let unreadable = |e: &dyn std::fmt::Display| cx.err(field, Problem::Unreadable(e.to_string()));
    let mut table = toml::Table::try_from(start).map_err(|e| unreadable(&e))?;
    replace(cx, field, &mut table, keys)?;
    AircraftParams::deserialize(Value::Table(table)).map_err(|e| unreadable(&e))
}

fn replace(cx: &Ctx<'_>, field: &str, into: &mut toml::Table, keys: &toml::Table) -> Result<()> {
    for (key, value) in keys {
        let path = format!("{field}.{key}");
        let Some(slot) = into.get_mut(key) else {
            let known: Vec<&str> = into.keys().map(String::as_str).collect();
            let known = known.join(", ");
            return Err(cx.err(&path, Problem::UnknownKey { known }));
        };
        let wrong = |expected: &'static str| cx.err(&path, Problem::WrongType { expected });
        match (&mut *slot, value) {
            (Value::Table(inner), Value::Table(keys)) => replace(cx, &path, inner, keys)?,
            (Value::Table(_), _) => return Err(wrong("a table")),
            (Value::Array(now), Value::Array(new)) => {
                let numbers: Option<Vec<Value>> =
                    new.iter().map(|v| number(v).map(Value::Float)).collect();
                match numbers {
                    Some(numbers) if numbers.len() == now.len() => *now = numbers,
                    _ => {
                        return Err(wrong(match now.len() {
                            3 => "a list of 3 numbers",
                            _ => "a list of numbers as long as the model's",
                        }));
                    }
                }
            }
            (Value::Array(_), _) => return Err(wrong("a list of numbers")),
            (now, new) => match number(new) {
                Some(x) => *now = Value::Float(x),
                None => return Err(wrong("a number")),
            },
        }
    }
    Ok(())
}

/// A TOML number as f64 (`mass_kg = 13` is 13.0).
fn number(v: &Value) -> Option<f64> {
    match v {
        Value::Float(x) => Some(*x),
        Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}
