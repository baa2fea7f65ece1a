//! The `Scope` FMU: inputs `in1` .. `in8`, each with a label, a unit and the plot it is
//! drawn in, and a page that plots them live. With `port` 0 (the default) it does
//! nothing, so that adding it to a loop changes nothing until asked. Otherwise
//! initialisation listens on `bind_address:port` (loopback unless `allow_remote`), sizes
//! the ring buffer for `history` seconds of steps of `step_size` and starts the server; each `fmi2DoStep(t, h)`
//! records the inputs at `t` into the ring without ever waiting (a `try_lock`; while the
//! server holds the ring, into a side buffer pushed at the next step), nothing else on the
//! master's thread. Terminate, reset, free and every error stop the server and free the
//! port. A `bind_address` other than loopback (with `allow_remote`) is warned of, naming it.

use std::net::{IpAddr, SocketAddr};
use std::path::Path;
use std::sync::{Arc, Mutex, TryLockError};

use fmu_runtime::{
    Model, ModelInfo, ModelResult, StateError, StateReader, StateWriter, StepOutcome, Values,
    Variable,
};
use serde::Deserialize;

use crate::http::{Server, ServerSettings, SharedRing};
use crate::page::{Channel, PageAssets, PageConfig};
use crate::ring::{resident, Ring};
use crate::{Sample, CHANNELS};

/// The default of `step_size`, the communication step the ring buffer is sized for (the loops' T).
pub const SAMPLE_TIME: f64 = 0.1;
/// The longest history (s).
pub const MAX_HISTORY: f64 = 3600.0;
/// The most samples the ring keeps (72 MB): `history / step_size` beyond it is refused.
pub const MAX_SAMPLES: usize = 1_000_000;

/// `resources/parameters.json` of the scope.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScopeConfig {
    /// Where the plotting library comes from (shown in the FMU's documentation).
    pub source: String,
    /// The defaults of the parameters `title` and `history`.
    pub title: String,
    pub history: f64,
}

/// Value references, dense per type.
mod vr {
    use crate::CHANNELS;
    /// Reals: `in1` .. `in8` are 0 .. 7.
    pub const HISTORY: u32 = CHANNELS as u32;
    pub const STEP_SIZE: u32 = HISTORY + 1;
    /// Integers: `plot1` .. `plot8` follow.
    pub const PORT: u32 = 0;
    pub const PLOT: u32 = 1;
    /// Boolean.
    pub const ALLOW_REMOTE: u32 = 0;
    /// Strings: `label1` .. `label8`, then `unit1` .. `unit8`, follow.
    pub const TITLE: u32 = 0;
    pub const BIND_ADDRESS: u32 = 1;
    pub const LABEL: u32 = 2;
    pub const UNIT: u32 = LABEL + CHANNELS as u32;
}

/// Why initialisation refuses the parameters.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SettingsError {
    #[error("bind_address {0:?} is not an IP address (say 127.0.0.1 or ::1)")]
    NotAnAddress(String),
    #[error("bind_address {0} is not a loopback address: the scope would show the loop to the network; set allow_remote = true to allow it (the page stays read-only)")]
    Remote(IpAddr),
    #[error("history = {history} s at step_size = {step_size} s is {samples} samples, more than the scope keeps ({MAX_SAMPLES}): shorten history or lengthen step_size")]
    TooLong {
        history: f64,
        step_size: f64,
        samples: f64,
    },
}

/// The parameters, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// `None`: the scope is off.
    pub address: Option<SocketAddr>,
    pub page: PageConfig,
    /// The ring's samples: `history` seconds of steps of `step_size`, and the sample at its
    /// start (0 when the scope is off).
    pub capacity: usize,
}

impl Settings {
    pub fn read(values: &Values) -> Result<Settings, SettingsError> {
        let channels = (0..CHANNELS as u32)
            .map(|k| Channel {
                label: values.string(vr::LABEL + k).to_owned(),
                unit: values.string(vr::UNIT + k).to_owned(),
                plot: values.integer(vr::PLOT + k) as u8, // 0 to 8, by its declared range
            })
            .collect();
        let page = PageConfig {
            title: values.string(vr::TITLE).to_owned(),
            history: values.real(vr::HISTORY),
            channels,
        };
        let step_size = values.real(vr::STEP_SIZE);
        let port = values.integer(vr::PORT) as u16; // 0 to 65535, by its declared range
        if port == 0 {
            return Ok(Settings {
                address: None,
                page,
                capacity: 0,
            });
        }
        let samples = (page.history / step_size).ceil() + 1.0;
        if samples > MAX_SAMPLES as f64 {
            return Err(SettingsError::TooLong {
                history: page.history,
                step_size,
                samples,
            });
        }
        let text = values.string(vr::BIND_ADDRESS).trim();
        let ip: IpAddr = text
            .parse()
            .map_err(|_| SettingsError::NotAnAddress(text.to_owned()))?;
        if !ip.is_loopback() && !values.boolean(vr::ALLOW_REMOTE) {
            return Err(SettingsError::Remote(ip));
        }
        Ok(Settings {
            address: Some(SocketAddr::new(ip, port)),
            page,
            capacity: samples as usize,
        })
    }
}

/// Samples a step may keep while the server holds the ring (a reader copies at most a
/// backlog chunk under the lock, microseconds): beyond it, the newest are not recorded.
const PENDING: usize = 4096;

/// A live scope.
#[derive(Debug)]
pub struct Scope {
    assets: PageAssets,
    /// While on: the ring the server reads, and the server.
    live: Option<(SharedRing, Server)>,
    /// Samples recorded while a reader held the ring, pushed at the next step that finds
    /// it free: a step never waits for the server.
    pending: Vec<Sample>,
    warnings: Vec<String>,
}

impl Model for Scope {
    const INFO: ModelInfo = ModelInfo {
        model_name: "Scope",
        model_identifier: "scope",
        description: "A live scope: serves a web page that plots its inputs in1..in8 as the loop runs (port 0, the default, is off)",
        sample_time: SAMPLE_TIME,
        default_stop_time: 300.0,
        can_handle_variable_communication_step_size: true,
        single_instance: false,
    };

    type Config = ScopeConfig;

    /// The server is started with parameters alone: a master's writes of `in1..in8` in
    /// initialisation mode do not restart it (and reload the page).
    const INITIALIZE_READS_INPUTS: bool = false;

    fn variables(config: &ScopeConfig) -> Vec<Variable> {
        // The inputs' units are parameters (`unit1` ..), so the description declares none.
        let mut variables: Vec<Variable> = (0..CHANNELS as u32)
            .map(|k| {
                Variable::real_input(
                    k,
                    &format!("in{}", k + 1),
                    "",
                    0.0,
                    &format!(
                        "Signal {}: drawn as label{0} in unit{0} on plot plot{0}",
                        k + 1
                    ),
                )
            })
            .collect();
        variables.push(
            Variable::real_parameter(vr::HISTORY, "history", "s", config.history, "Seconds of simulated time kept for a browser that connects later, and shown (a ring buffer of history / step_size samples, sized at initialisation)")
                .range(1.0, MAX_HISTORY),
        );
        variables.push(
            Variable::real_parameter(vr::STEP_SIZE, "step_size", "s", SAMPLE_TIME, "The master's communication step, which the ring buffer is sized for: a finer step keeps proportionally less than history")
                .range(1e-4, 10.0),
        );
        variables.push(
            Variable::integer_parameter(
                vr::PORT,
                "port",
                0,
                "TCP port of the page, http://<bind_address>:<port>/; 0 switches the scope off",
            )
            .integer_range(0, i32::from(u16::MAX)),
        );
        for k in 0..CHANNELS as u32 {
            let n = k + 1;
            variables.push(Variable::integer_parameter(vr::PLOT + k, &format!("plot{n}"), 1, &format!("The plot in{n} is drawn in (inputs with the same number share one); 0 hides it")).integer_range(0, CHANNELS as i32));
        }
        variables.push(Variable::boolean_parameter(
            vr::ALLOW_REMOTE,
            "allow_remote",
            false,
            "Allow a bind_address other than loopback (the page is read-only all the same)",
        ));
        variables.push(Variable::string_parameter(
            vr::TITLE,
            "title",
            &config.title,
            "The page's title",
        ));
        variables.push(Variable::string_parameter(
            vr::BIND_ADDRESS,
            "bind_address",
            "127.0.0.1",
            "IP address to listen on; anything but loopback needs allow_remote",
        ));
        for k in 0..CHANNELS as u32 {
            let n = k + 1;
            variables.push(Variable::string_parameter(
                vr::LABEL + k,
                &format!("label{n}"),
                &format!("in{n}"),
                &format!("Name of in{n} on the page"),
            ));
        }
        for k in 0..CHANNELS as u32 {
            let n = k + 1;
            variables.push(Variable::string_parameter(
                vr::UNIT + k,
                &format!("unit{n}"),
                "",
                &format!("Unit of in{n} on the page (text)"),
            ));
        }
        variables
    }

    fn new(_config: &ScopeConfig, resources: &Path) -> ModelResult<Self> {
        let mut pending = resident(PENDING);
        pending.clear();
        Ok(Scope {
            assets: PageAssets::load(resources)?,
            live: None,
            pending,
            warnings: Vec::new(),
        })
    }

    fn initialize(&mut self, _start_time: f64, values: &mut Values) -> ModelResult<()> {
        self.enter_safe_state();
        let settings = Settings::read(values)?;
        let Some(address) = settings.address else {
            return Ok(());
        };
        let ring: SharedRing = Arc::new(Mutex::new(Ring::with_capacity(settings.capacity)));
        let server = Server::start(
            ServerSettings::new(address, self.assets.page(&settings.page).into()),
            ring.clone(),
        )?;
        if !address.ip().is_loopback() {
            self.warnings.push(format!(
                "allow_remote: the scope serves http://{}/ beyond this machine; whoever reaches that address can watch the loop (read-only)",
                server.address()
            ));
        }
        self.live = Some((ring, server));
        Ok(())
    }

    fn calculate_outputs(&mut self, _values: &mut Values) {}

    fn do_step(&mut self, time: f64, _h: f64, values: &mut Values) -> ModelResult<StepOutcome> {
        if let Some((ring, _)) = &self.live {
            let mut sample = Sample {
                time,
                values: [0.0; CHANNELS],
            };
            sample.values.copy_from_slice(&values.reals[..CHANNELS]);
            let free = match ring.try_lock() {
                Ok(ring) => Some(ring),
                Err(TryLockError::Poisoned(poisoned)) => Some(poisoned.into_inner()),
                Err(TryLockError::WouldBlock) => None,
            };
            match free {
                Some(mut ring) => {
                    self.pending.drain(..).for_each(|s| ring.push(s));
                    ring.push(sample);
                }
                None if self.pending.len() < PENDING => self.pending.push(sample),
                None => {}
            }
        }
        Ok(StepOutcome::Continue)
    }

    /// A scope has no state of its own to save: what it recorded stays on the page.
    fn save_state(&self, _writer: &mut StateWriter) {}

    fn restore_state(
        &mut self,
        _reader: &mut StateReader,
        _values: &Values,
    ) -> Result<(), StateError> {
        Ok(())
    }

    fn take_warnings(&mut self) -> Vec<String> {
        std::mem::take(&mut self.warnings)
    }

    /// Stops the server and frees the port (terminate, reset, free, errors).
    fn enter_safe_state(&mut self) {
        if let Some((_, mut server)) = self.live.take() {
            server.stop();
        }
    }
}
