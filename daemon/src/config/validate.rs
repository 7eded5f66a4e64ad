//! From the parsed document to [`DaemonConfig`]: first the shape (every key known, every value
//! of its key's TOML type), then each key's range or choices, then the constraints between
//! keys. Ranges, defaults and the "allowed" text all come from [`super::keys`].

use std::path::{Path, PathBuf};

use balance_control::reference::Trajectory;

use super::error::{ConfigError, ConfigProblem};
use super::keys::{
    self, AbsolutePath, Bool, Choice, Cross, FilePath, Float, Int, Key, KeyKind, Name,
    TrajectoryKind,
};
use super::{
    config_dir, lookup, BringUpConfig, DaemonConfig, IpcConfig, LimitsConfig, LoopConfig,
    ReferenceConfig, RtConfig, SetpointEnvelope, TelemetryConfig,
};

/// Builds validation errors for one origin (a file, a `--set` or the command line) and reads
/// typed values from one document.
pub(super) struct Check<'a> {
    pub origin: &'a str,
    pub doc: &'a toml::Table,
}

/// The value as an error shows it: TOML, cut at 60 characters.
pub(super) fn shown(value: &toml::Value) -> String {
    let text = value.to_string();
    let text = text.trim();
    if text.chars().count() > 60 {
        format!("{}...", text.chars().take(60).collect::<String>())
    } else {
        text.to_string()
    }
}

impl Check<'_> {
    pub fn error(
        &self,
        key: &str,
        value: Option<String>,
        problem: ConfigProblem,
        allowed: String,
    ) -> ConfigError {
        ConfigError::invalid(self.origin, key, value, problem, allowed)
    }

    fn missing(&self, key: &str, kind: &dyn KeyKind) -> ConfigError {
        self.error(key, None, ConfigProblem::Missing, kind.allowed())
    }

    /// The error for a value of the wrong TOML type.
    fn wrong_type(&self, key: &str, value: &toml::Value, kind: &dyn KeyKind) -> ConfigError {
        self.error(
            key,
            Some(shown(value)),
            ConfigProblem::WrongType {
                detail: format!(
                    "expected {}, found {}",
                    kind.toml_type().describe(),
                    value.type_str()
                ),
            },
            kind.allowed(),
        )
    }

    /// Every key of `table` (at dotted `prefix`) is known and of its type; tables recursively.
    pub fn shape(&self, table: &toml::Table, prefix: &str) -> Result<(), ConfigError> {
        for (name, value) in table {
            let dotted = if prefix.is_empty() {
                name.clone()
            } else {
                format!("{prefix}.{name}")
            };
            if keys::is_table(&dotted) {
                match value {
                    toml::Value::Table(inner) => self.shape(inner, &dotted)?,
                    _ => {
                        return Err(self.error(
                            &dotted,
                            Some(shown(value)),
                            ConfigProblem::WrongType {
                                detail: format!("expected a table, found {}", value.type_str()),
                            },
                            "a table".to_string(),
                        ))
                    }
                }
                continue;
            }
            let Some(key) = keys::find(&dotted) else {
                let known: Vec<String> = keys::children(prefix)
                    .iter()
                    .map(|name| format!("`{name}`"))
                    .collect();
                return Err(self.error(
                    &dotted,
                    Some(shown(value)),
                    ConfigProblem::UnknownKey,
                    format!("one of {}", known.join(", ")),
                ));
            };
            if !key.kind().toml_type().admits(value) {
                return Err(self.wrong_type(&dotted, value, key.kind()));
            }
        }
        Ok(())
    }

    /// The error for a replaced key of the document, if it has one: an old file must not
    /// silently run on a default.
    /// `rate_hz` is the rate the configuration will run at, for the conversion.
    pub fn replaced(&self, rate_hz: Option<i64>) -> Option<ConfigError> {
        keys::REPLACED.iter().find_map(|&(old, new)| {
            let value = lookup(self.doc, old)?;
            let rate = rate_hz.or(keys::RATE_HZ.kind.default).unwrap_or(1000);
            let how = match value.as_integer() {
                Some(periods) if rate > 0 && old == "loop.stale_limit_periods" => format!(
                    "a time in ms; {periods} periods at {rate} Hz were {} ms",
                    periods as f64 * 1000.0 / rate as f64
                ),
                _ => keys::allowed(new),
            };
            Some(self.error(
                old,
                Some(shown(value)),
                ConfigProblem::Replaced {
                    by: new.to_string(),
                },
                how,
            ))
        })
    }

    /// The value at `key`, if the document has one.
    fn get(&self, key: &str) -> Option<&toml::Value> {
        lookup(self.doc, key)
    }

    /// An integer key; `None` when it is absent and has no default.
    fn int_at(&self, key: &str, kind: &Int) -> Result<Option<i64>, ConfigError> {
        let v = match self.get(key) {
            None => return Ok(kind.default),
            Some(toml::Value::Integer(v)) => *v,
            Some(other) => return Err(self.wrong_type(key, other, kind)),
        };
        if (kind.min..=kind.max).contains(&v) {
            Ok(Some(v))
        } else {
            Err(self.error(
                key,
                Some(v.to_string()),
                ConfigProblem::OutOfRange,
                kind.allowed(),
            ))
        }
    }

    /// An integer key with a default.
    fn int(&self, key: &Key<Int>) -> Result<i64, ConfigError> {
        self.int_at(key.name, &key.kind)?
            .ok_or_else(|| self.missing(key.name, &key.kind))
    }

    /// A float key, finite and in its range.
    fn float_at(&self, key: &str, kind: &Float) -> Result<f64, ConfigError> {
        let v = match self.get(key) {
            None => kind.default.ok_or_else(|| self.missing(key, kind))?,
            Some(toml::Value::Float(v)) => *v,
            Some(toml::Value::Integer(v)) => *v as f64,
            Some(other) => return Err(self.wrong_type(key, other, kind)),
        };
        let problem = if !v.is_finite() {
            ConfigProblem::NotFinite
        } else if !kind.range.contains(v) {
            ConfigProblem::OutOfRange
        } else {
            return Ok(v);
        };
        Err(self.error(key, Some(v.to_string()), problem, kind.allowed()))
    }

    fn float(&self, key: &Key<Float>) -> Result<f64, ConfigError> {
        self.float_at(key.name, &key.kind)
    }

    /// A constraint between two keys: `holds`, or an error about `key` whose allowed text
    /// names the other key's value.
    fn cross(
        &self,
        key: &str,
        value: String,
        holds: bool,
        allowed_given: String,
    ) -> Result<(), ConfigError> {
        if holds {
            Ok(())
        } else {
            Err(self.error(key, Some(value), ConfigProblem::OutOfRange, allowed_given))
        }
    }

    fn bool(&self, key: &Key<Bool>) -> Result<bool, ConfigError> {
        match self.get(key.name) {
            None => Ok(key.kind.default),
            Some(toml::Value::Boolean(v)) => Ok(*v),
            Some(other) => Err(self.wrong_type(key.name, other, &key.kind)),
        }
    }

    /// A string key's value, if present.
    fn string(&self, key: &str, kind: &dyn KeyKind) -> Result<Option<&str>, ConfigError> {
        match self.get(key) {
            None => Ok(None),
            Some(toml::Value::String(v)) => Ok(Some(v)),
            Some(other) => Err(self.wrong_type(key, other, kind)),
        }
    }

    /// `value` as one of the choices, named `key` in the error.
    pub fn choice_of<T: Copy + PartialEq + Sync>(
        &self,
        key: &str,
        kind: &Choice<T>,
        value: &str,
    ) -> Result<T, ConfigError> {
        kind.find(value).ok_or_else(|| {
            self.error(
                key,
                Some(format!("{value:?}")),
                ConfigProblem::NotAChoice,
                kind.allowed(),
            )
        })
    }

    fn choice_at<T: Copy + PartialEq + Sync>(
        &self,
        key: &str,
        kind: &Choice<T>,
    ) -> Result<T, ConfigError> {
        match self.string(key, kind)? {
            Some(v) => self.choice_of(key, kind, v),
            None => kind.default.ok_or_else(|| self.missing(key, kind)),
        }
    }

    fn choice<T: Copy + PartialEq + Sync>(&self, key: &Key<Choice<T>>) -> Result<T, ConfigError> {
        self.choice_at(key.name, &key.kind)
    }

    /// `value` as a name, named `key` in the error.
    pub fn name_of(&self, key: &str, kind: &Name, value: &str) -> Result<String, ConfigError> {
        if kind.admits(value) {
            Ok(value.to_string())
        } else {
            Err(self.error(
                key,
                Some(format!("{value:?}")),
                ConfigProblem::Malformed,
                kind.allowed(),
            ))
        }
    }

    fn name(&self, key: &Key<Name>) -> Result<String, ConfigError> {
        match (self.string(key.name, &key.kind)?, key.kind.default) {
            (Some(v), _) | (None, Some(v)) => self.name_of(key.name, &key.kind, v),
            (None, None) => Err(self.missing(key.name, &key.kind)),
        }
    }

    fn path(&self, key: &Key<FilePath>, base: &Path) -> Result<PathBuf, ConfigError> {
        let v = self
            .string(key.name, &key.kind)?
            .ok_or_else(|| self.missing(key.name, &key.kind))?;
        if v.is_empty() || v.contains('\0') {
            return Err(self.error(
                key.name,
                Some(format!("{v:?}")),
                ConfigProblem::Malformed,
                key.kind.allowed(),
            ));
        }
        Ok(base.join(v))
    }

    fn absolute_path(&self, key: &Key<AbsolutePath>) -> Result<Option<PathBuf>, ConfigError> {
        let Some(v) = self.string(key.name, &key.kind)? else {
            return Ok(None);
        };
        if !Path::new(v).is_absolute() || v.contains('\0') {
            return Err(self.error(
                key.name,
                Some(format!("{v:?}")),
                ConfigProblem::Malformed,
                key.kind.allowed(),
            ));
        }
        Ok(Some(PathBuf::from(v)))
    }
}

/// Validates the (merged) document, whose shape [`Check::shape`] has accepted, as the
/// configuration in `path`.
pub(super) fn validate(check: &Check<'_>, path: &Path) -> Result<DaemonConfig, ConfigError> {
    let base = config_dir(path);

    let robot_name = check.name(&keys::ROBOT_NAME)?;
    let robot_model = check.path(&keys::ROBOT_MODEL, &base)?;
    let controller = check.choice(&keys::CONTROLLER)?;
    let gains = check.path(&keys::GAINS, &base)?;
    let auto_arm = check.bool(&keys::AUTO_ARM)?;

    let rate_hz = check.int(&keys::RATE_HZ)? as u32;
    let control_loop = loop_config(check, rate_hz)?;
    let rt = rt_config(check)?;
    let limits = limits_config(check, rate_hz)?;
    let reference = reference_config(check, rate_hz)?;
    let telemetry = TelemetryConfig {
        rate_hz: check.float(&keys::TELEMETRY_RATE_HZ)?,
    };
    let ipc = IpcConfig {
        root_path: check.absolute_path(&keys::ROOT_PATH)?,
        prefix: check.name(&keys::PREFIX)?,
    };

    Ok(DaemonConfig {
        path: path.to_path_buf(),
        robot_name,
        robot_model,
        controller,
        gains,
        auto_arm,
        control_loop,
        rt,
        limits,
        reference,
        telemetry,
        ipc,
        file_hash: 0,
        overrides: Vec::new(),
        sets: Vec::new(),
        file_text: String::new(),
    })
}

/// `[loop]` after `loop.rate_hz`, which the other sections bound themselves by.
fn loop_config(check: &Check<'_>, rate_hz: u32) -> Result<LoopConfig, ConfigError> {
    Ok(LoopConfig {
        rate_hz,
        trigger: check.choice(&keys::TRIGGER)?,
        wait: check.choice(&keys::WAIT)?,
        hybrid: crate::hybrid::HybridSettings {
            min_guard_ns: check.int(&keys::HYBRID_GUARD_US)? as u64 * 1000,
            min_window_ns: check.int(&keys::HYBRID_WINDOW_US)? as u64 * 1000,
            adapt: check.bool(&keys::HYBRID_ADAPT)?,
        },
        hybrid_max_spin_duty: check.float(&keys::HYBRID_MAX_SPIN_DUTY)?,
        deadline_budget_ns: check.int(&keys::DEADLINE_BUDGET_US)? as u64 * 1000,
        stale_limit_ns: stale_limit_ns(check, rate_hz)?,
        event_timeout_ns: check.int(&keys::EVENT_TIMEOUT_MS)? as u64 * 1_000_000,
        clock: check.choice(&keys::CLOCK)?,
    })
}

fn rt_config(check: &Check<'_>) -> Result<RtConfig, ConfigError> {
    Ok(RtConfig {
        cpu: check
            .int_at(keys::CPU.name, &keys::CPU.kind)?
            .map(|cpu| cpu as usize),
        priority: check.int(&keys::PRIORITY)? as u8,
        lock_memory: check.bool(&keys::LOCK_MEMORY)?,
        hold_dma_latency: check.bool(&keys::HOLD_DMA_LATENCY)?,
        required: check.bool(&keys::REQUIRED)?,
    })
}

/// `[limits]`, with the two bounds that only make sense against another key: the arm angle
/// below the fall angle, and the track's ends in order.
fn limits_config(check: &Check<'_>, rate_hz: u32) -> Result<LimitsConfig, ConfigError> {
    let i_max_a = check.float(&keys::I_MAX_A)?;
    let fall_deg = check.float(&keys::FALL_ANGLE_DEG)?;
    let arm_deg = check.float(&keys::ARM_ANGLE_DEG)?;
    check.cross(
        keys::ARM_ANGLE_DEG.name,
        arm_deg.to_string(),
        arm_deg < fall_deg,
        keys::ARM_ANGLE_DEG.kind.allowed_given(fall_deg),
    )?;
    let slew_a_per_ms = check.float(&keys::SLEW_A_PER_MS)?;
    let consecutive_rejections = check.int(&keys::CONSECUTIVE_REJECTIONS)? as u32;
    let resume_within_ns = check.int(&keys::RESUME_WITHIN_MS)? as u64 * 1_000_000;
    let bringup = bringup_config(check)?;
    Ok(LimitsConfig {
        i_max_a,
        slew_a_per_ms,
        fall_angle_rad: fall_deg.to_radians(),
        arm_angle_rad: arm_deg.to_radians(),
        consecutive_rejections,
        resume_within_ns,
        bringup,
        envelope: envelope(check, rate_hz)?,
    })
}

fn bringup_config(check: &Check<'_>) -> Result<BringUpConfig, ConfigError> {
    Ok(BringUpConfig {
        current_a: check.float(&keys::BRINGUP_CURRENT_A)?,
        duration_ns: check.int(&keys::BRINGUP_DURATION_MS)? as u64 * 1_000_000,
        min_speed_m_s: check.float(&keys::BRINGUP_MIN_SPEED_M_S)?,
    })
}

/// The setpoint envelope: what a client may ask of the robot.
fn envelope(check: &Check<'_>, rate_hz: u32) -> Result<SetpointEnvelope, ConfigError> {
    let x_min_m = check.float(&keys::X_MIN_M)?;
    let x_max_m = check.float(&keys::X_MAX_M)?;
    check.cross(
        keys::X_MAX_M.name,
        x_max_m.to_string(),
        x_max_m > x_min_m,
        keys::X_MAX_M.kind.allowed_given(x_min_m),
    )?;
    Ok(SetpointEnvelope {
        x_min_m,
        x_max_m,
        speed_max_m_s: check.float(&keys::SPEED_MAX_M_S)?,
        accel_max_m_s2: check.float(&keys::ACCEL_MAX_M_S2)?,
        yaw_rate_max_rad_s: check.float(&keys::YAW_RATE_MAX_RAD_S)?,
        yaw_accel_max_rad_s2: check.float(&keys::YAW_ACCEL_MAX_RAD_S2)?,
        theta_d_max_rad: keys::THETA_D_MAX_RAD,
        // The file's own sines are held to the same bound (`reference.*.frequency_hz`).
        frequency_max_hz: f64::from(rate_hz) / 2.0,
    })
}

fn reference_config(check: &Check<'_>, rate_hz: u32) -> Result<ReferenceConfig, ConfigError> {
    let [x, psi] = keys::TRAJECTORY_AXES;
    Ok(ReferenceConfig {
        x: trajectory(check, x, rate_hz)?,
        psi: trajectory(check, psi, rate_hz)?,
        theta_d_rad: check.float(&keys::THETA_D_RAD)?,
    })
}

/// `loop.stale_limit_ms` in ns: its range, and at least 2 control periods, so that one
/// sample that arrives a period late is not already stale.
fn stale_limit_ns(check: &Check<'_>, rate_hz: u32) -> Result<u64, ConfigError> {
    let key = &keys::STALE_LIMIT_MS;
    let ms = check.int(key)?;
    let limit_ns = ms as u64 * 1_000_000;
    let Some(Cross::AtLeastPeriods { periods, .. }) = key.kind.cross else {
        return Ok(limit_ns);
    };
    let written = match check.get(key.name) {
        Some(_) => ms.to_string(),
        None => format!("{ms} (the default)"),
    };
    check.cross(
        key.name,
        written,
        limit_ns >= u64::from(periods) * super::period_ns(rate_hz),
        key.kind.allowed_given(f64::from(rate_hz)),
    )?;
    Ok(limit_ns)
}

/// The trajectory of `reference.<axis>`: hold 0 when absent, else its kind with exactly that
/// kind's parameters.
fn trajectory(check: &Check<'_>, axis: &str, rate_hz: u32) -> Result<Trajectory, ConfigError> {
    let table = format!("reference.{axis}");
    if check.get(&table).is_none() {
        return Ok(Trajectory::Hold { value: 0.0 });
    }
    let key = |param: &str| format!("{table}.{param}");
    let kind = check.choice_at(&key("kind"), &keys::TRAJECTORY_KIND.kind)?;
    let wanted = kind.params();
    for (name, _) in keys::TRAJECTORY_PARAMS {
        if let Some(v) = check.get(&key(name)) {
            if !wanted.contains(&name) {
                let kind_name = keys::TRAJECTORY_KIND.kind.name_of(kind).unwrap_or("?");
                return Err(check.error(
                    &key(name),
                    Some(match v {
                        toml::Value::Float(f) => f.to_string(),
                        other => shown(other),
                    }),
                    ConfigProblem::UnknownKey,
                    format!("for kind \"{kind_name}\": {}", wanted.join(", ")),
                ));
            }
        }
    }
    let param = |spec: &Key<Float>| -> Result<f64, ConfigError> {
        let name = key(spec.name.trim_start_matches("reference.*."));
        let v = check.float_at(&name, &spec.kind)?;
        if let Some(Cross::UpToHalf(_)) = spec.kind.cross {
            check.cross(
                &name,
                v.to_string(),
                v <= f64::from(rate_hz) / 2.0,
                spec.kind.allowed_given(f64::from(rate_hz)),
            )?;
        }
        Ok(v)
    };
    Ok(match kind {
        TrajectoryKind::Hold => Trajectory::Hold {
            value: param(&keys::VALUE)?,
        },
        TrajectoryKind::Step => Trajectory::Step {
            initial: param(&keys::INITIAL)?,
            final_value: param(&keys::FINAL)?,
            at_s: param(&keys::AT_S)?,
        },
        TrajectoryKind::Ramp => Trajectory::Ramp {
            initial: param(&keys::INITIAL)?,
            rate_per_s: param(&keys::RATE_PER_S)?,
            start_s: param(&keys::START_S)?,
        },
        TrajectoryKind::Sine => Trajectory::Sine {
            offset: param(&keys::OFFSET)?,
            amplitude: param(&keys::AMPLITUDE)?,
            frequency_hz: param(&keys::FREQUENCY_HZ)?,
            phase_rad: param(&keys::PHASE_RAD)?,
        },
    })
}
