//! A clean-up variant from the command line, shared by the clean-up examples:
//! `NAME:key=value,...`, starting from the default clean-up. The keys are the [`FeetCleanup`]
//! fields (`boundaries`, `lift`, `glide`, `pin`, `key_blend` as true/false;
//! `contact_height_cm`, `contact_speed_cm_s`, `fade_seconds`, `settle_cm`, `rotation_scale` as
//! numbers; `rig` as model/retargeted/auto).

use mib_core::{FeetCleanup, Rig};

/// The variant `spec` names: its name and its settings.
pub fn variant(spec: &str) -> Result<(String, FeetCleanup), Box<dyn std::error::Error>> {
    let (name, keys) = spec.split_once(':').unwrap_or((spec, ""));
    let mut c = FeetCleanup::default();
    for kv in keys.split(',').filter(|s| !s.is_empty()) {
        let (k, v) = kv.split_once('=').ok_or(format!("{kv:?}: key=value"))?;
        let flag = || v.parse::<bool>().map_err(|e| format!("{k}={v}: {e}"));
        let num = || v.parse::<f64>().map_err(|e| format!("{k}={v}: {e}"));
        match k {
            "boundaries" => c.boundaries = flag()?,
            "lift" => c.lift = flag()?,
            "glide" => c.glide = flag()?,
            "pin" => c.pin = flag()?,
            "key_blend" => c.key_blend = flag()?,
            "contact_height_cm" => c.contact_height_cm = num()?,
            "contact_speed_cm_s" => c.contact_speed_cm_s = num()?,
            "fade_seconds" => c.fade_seconds = num()?,
            "settle_cm" => c.settle_cm = num()?,
            "rotation_scale" => c.rotation_scale = num()?,
            "rig" => {
                c.rig = match v {
                    "model" => Rig::Model,
                    "retargeted" => Rig::Retargeted,
                    "auto" => Rig::Auto,
                    _ => return Err(format!("rig {v:?}: model, retargeted or auto").into()),
                }
            }
            _ => return Err(format!("unknown clean-up key {k:?}").into()),
        }
    }
    Ok((name.to_string(), c))
}
