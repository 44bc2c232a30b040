//! ONNX Runtime at the edge: finding and loading the runtime library, one session per source
//! model sharing one global thread pool, and shape checks against the config.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::session::Session;
use ort::value::{TensorRef, ValueType};

use crate::config::Source;

/// Where the runtime library comes from when nothing says otherwise: the `onnxruntime` wheel
/// that `scripts/setup.sh` unpacks into `.ort/`.
pub const WHEEL_LIB: &str = ".ort/onnxruntime/capi/libonnxruntime.so.1.32.0";

/// Inference errors.
#[derive(Debug, thiserror::Error)]
pub enum InferError {
    /// No runtime library found.
    #[error("ONNX Runtime library not found (looked at {looked})")]
    NoRuntime {
        /// The places tried.
        looked: String,
    },
    /// The library failed to load.
    #[error("cannot load ONNX Runtime from `{path}`: {reason}")]
    LoadRuntime {
        /// The library.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A session could not be created.
    #[error("source `{source_name}`: ONNX Runtime cannot load `{path}`: {reason}")]
    Session {
        /// The source.
        source_name: String,
        /// The model.
        path: PathBuf,
        /// Why.
        reason: Cause,
    },
    /// The model's input or output does not fit the config.
    #[error("source `{source_name}`: {what}: expected {expected}, the model has {actual}")]
    Shape {
        /// The source.
        source_name: String,
        /// Which tensor.
        what: String,
        /// What the config implies.
        expected: String,
        /// What the model declares.
        actual: String,
    },
    /// Running the model failed.
    #[error("source `{source_name}`: inference failed: {reason}")]
    Run {
        /// The source.
        source_name: String,
        /// Why.
        reason: Cause,
    },
}

/// Why a session could not be made or run: ONNX Runtime's own error, kept as it is, or what
/// ghlog found.
#[derive(Debug, thiserror::Error)]
pub enum Cause {
    /// ONNX Runtime's error.
    #[error(transparent)]
    Ort(#[from] ort::Error),
    /// The runtime was never loaded ([`init_runtime`] first).
    #[error("ONNX Runtime is not loaded")]
    NotLoaded,
    /// The CUDA execution provider did not start.
    #[error("CUDA execution provider: {0}")]
    Cuda(ort::Error),
    /// `--device cuda` in a build without it.
    #[error("this build has no CUDA execution provider (build with `--features cuda`)")]
    NoCuda,
    /// The run gave no output of the model's output name.
    #[error("no output `{0}`")]
    NoOutput(String),
    /// The output is not `[n, classes, height, width]`.
    #[error("output shape {0:?}")]
    OutputShape(Vec<usize>),
    /// The output has no pixels or no classes.
    #[error("the model's output has no pixels (0x0) or no classes")]
    EmptyOutput,
}

/// Why the runtime could not be loaded, kept as data (a path may hold any character).
#[derive(Debug, Clone)]
enum RuntimeFailure {
    NotFound(String),
    Load { path: PathBuf, reason: String },
}

/// The loaded runtime: its library, the pool size it was set up with, and the environment.
type Loaded = (PathBuf, usize, ort::environment::Environment);

static RUNTIME: OnceLock<Result<Loaded, RuntimeFailure>> = OnceLock::new();

/// Candidate library paths, in order: the explicit one, `ORT_DYLIB_PATH`, the wheel under the
/// current directory, the wheel under the workspace the executable was built in (where the build
/// saw it, then above the executable: a `target/` folder that is a link, or a `CARGO_TARGET_DIR`
/// elsewhere, puts the executable outside its workspace).
pub fn library_candidates(explicit: Option<&Path>) -> Vec<PathBuf> {
    if let Some(p) = explicit {
        return vec![p.to_path_buf()];
    }
    let mut out = Vec::new();
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        return vec![PathBuf::from(p)];
    }
    out.push(PathBuf::from(WHEEL_LIB));
    // This crate is `<workspace>/crates/ghlog-infer`.
    if let Some(workspace) = Path::new(env!("CARGO_MANIFEST_DIR")).ancestors().nth(2) {
        out.push(workspace.join(WHEEL_LIB));
    }
    if let Ok(exe) = std::env::current_exe() {
        // target/<profile>/ghlog (or target/<profile>/deps/<test>) -> the workspace root.
        for up in exe.ancestors().skip(2).take(3) {
            out.push(up.join(WHEEL_LIB));
        }
    }
    out
}

/// Whether the pool's idle threads spin a while before they sleep (ONNX Runtime's default):
/// off unless `GHLOG_ORT_SPIN=1`. Two side-by-side runs of the pseudolabel benchmark disagreed on
/// which is faster (`docs/benchmarks.md`), and spinning costs 10-17% more CPU time, which the
/// pipeline's own threads need on a small machine.
pub fn spinning() -> bool {
    std::env::var("GHLOG_ORT_SPIN").is_ok_and(|v| v.trim() == "1")
}

/// Loads ONNX Runtime once per process, with one global intra-op pool of `threads` threads
/// (0 = one per core) shared by every session: per-session pools spin idle threads that steal
/// the cores from each other.
pub fn init_runtime(explicit: Option<&Path>, threads: usize) -> Result<PathBuf, InferError> {
    let result = RUNTIME.get_or_init(|| {
        let candidates = library_candidates(explicit);
        let Some(path) = candidates.iter().find(|p| p.is_file()).cloned() else {
            return Err(RuntimeFailure::NotFound(
                candidates
                    .iter()
                    .map(|p| format!("`{}`", p.display()))
                    .collect::<Vec<_>>()
                    .join(", "),
            ));
        };
        let fail = |e: &dyn std::fmt::Display| RuntimeFailure::Load {
            path: path.clone(),
            reason: e.to_string(),
        };
        let builder = ort::init_from(&path).map_err(|e| fail(&e))?;
        let pool = ort::environment::GlobalThreadPoolOptions::default()
            .with_intra_threads(threads)
            .and_then(|p| p.with_spin_control(spinning()))
            .map_err(|e| fail(&e))?;
        let env = builder
            .with_name("ghlog")
            .with_global_thread_pool(pool)
            .build()
            .map_err(|e| fail(&e))?;
        Ok((path, threads, env))
    });
    match result {
        Ok((loaded, pool, _)) => {
            // One runtime per process: a later caller asking for another library or pool size
            // would silently get the first one's.
            let wanted = library_candidates(explicit);
            if explicit.is_some() && wanted.first() != Some(loaded) {
                return Err(InferError::LoadRuntime {
                    path: wanted.first().cloned().unwrap_or_default(),
                    reason: format!(
                        "this process already runs ONNX Runtime from `{}`",
                        loaded.display()
                    ),
                });
            }
            if *pool != threads {
                return Err(InferError::LoadRuntime {
                    path: loaded.clone(),
                    reason: format!(
                        "this process already runs ONNX Runtime with {pool} threads, not {threads}"
                    ),
                });
            }
            Ok(loaded.clone())
        }
        Err(RuntimeFailure::NotFound(looked)) => Err(InferError::NoRuntime {
            looked: looked.clone(),
        }),
        Err(RuntimeFailure::Load { path, reason }) => Err(InferError::LoadRuntime {
            path: path.clone(),
            reason: reason.clone(),
        }),
    }
}

/// Where a model runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Device {
    /// ONNX Runtime's CPU execution provider.
    #[default]
    Cpu,
    /// The CUDA execution provider (needs the `cuda` feature and a CUDA-enabled runtime library).
    Cuda,
}

impl Device {
    /// Whether this build can use the device.
    pub fn available(self) -> bool {
        match self {
            Device::Cpu => true,
            Device::Cuda => cfg!(feature = "cuda"),
        }
    }
}

/// The custom metadata value `key` of an ONNX file (`metadata_props`), or `None` when the
/// model has none under that key. Needs [`init_runtime`] first.
pub fn model_metadata(path: &Path, key: &str) -> Result<Option<String>, InferError> {
    let err = |reason: Cause| InferError::Session {
        source_name: "model".into(),
        path: path.to_path_buf(),
        reason,
    };
    let Some(Ok((_, _, env))) = RUNTIME.get() else {
        return Err(err(Cause::NotLoaded));
    };
    let mut builder = Session::builder(env).map_err(|e| err(e.into()))?;
    let session = builder.commit_from_file(path).map_err(|e| err(e.into()))?;
    let meta = session.metadata().map_err(|e| err(e.into()))?;
    Ok(meta.custom(key))
}

/// A loaded source model.
pub struct SourceModel {
    /// The validated source.
    pub source: Source,
    session: Session,
    input_name: String,
    output_name: String,
}

fn dims_of(v: &ValueType) -> Option<Vec<i64>> {
    match v {
        ValueType::Tensor { shape, .. } => Some(shape.to_vec()),
        _ => None,
    }
}

/// A session's output names, for messages: `` `logits`, `aux` ``.
fn output_names(session: &Session) -> String {
    session
        .outputs()
        .iter()
        .map(|o| format!("`{}`", o.name()))
        .collect::<Vec<_>>()
        .join(", ")
}

fn fmt_dims(d: &[i64]) -> String {
    let parts: Vec<String> = d
        .iter()
        .map(|x| if *x < 0 { "?".into() } else { x.to_string() })
        .collect();
    format!("[{}]", parts.join(", "))
}

impl SourceModel {
    /// Opens a session and checks that the model takes `[N, 3, height, width]` and gives
    /// `[N, classes, height, width]` logits (dynamic dimensions accepted). Needs
    /// [`init_runtime`] first. Runs on the CPU.
    pub fn load(source: Source) -> Result<Self, InferError> {
        Self::load_on(source, Device::Cpu)
    }

    /// [`SourceModel::load`] on a device. CUDA is required, not tried: a session that cannot
    /// use it is an error, never a silent fall-back to the CPU.
    pub fn load_on(source: Source, device: Device) -> Result<Self, InferError> {
        let err = |reason: Cause| InferError::Session {
            source_name: source.name.clone(),
            path: source.model.clone(),
            reason,
        };
        let Some(Ok((_, _, env))) = RUNTIME.get() else {
            return Err(err(Cause::NotLoaded));
        };
        let builder = Session::builder(env).map_err(|e| err(e.into()))?;
        let builder = match device {
            Device::Cpu => builder,
            #[cfg(feature = "cuda")]
            Device::Cuda => builder
                .with_execution_providers([ort::ep::CUDA::default().build().error_on_failure()])
                .map_err(|e| err(Cause::Cuda(ort::Error::from(e))))?,
            #[cfg(not(feature = "cuda"))]
            Device::Cuda => return Err(err(Cause::NoCuda)),
        };
        let session = builder
            .with_optimization_level(ort::session::builder::GraphOptimizationLevel::Level3)
            .map_err(|e| err(ort::Error::from(e).into()))?
            .commit_from_file(&source.model)
            .map_err(|e| err(e.into()))?;
        let shape_err = |what: &str, expected: String, actual: String| InferError::Shape {
            source_name: source.name.clone(),
            what: what.to_string(),
            expected,
            actual,
        };
        let [input] = session.inputs() else {
            return Err(shape_err(
                "inputs",
                "1 input".into(),
                format!("{}", session.inputs().len()),
            ));
        };
        let (w, h) = (
            i64::from(source.input.width),
            i64::from(source.input.height),
        );
        let want_in = [-1, 3, h, w];
        let float = |v: &ValueType| {
            matches!(
                v,
                ValueType::Tensor {
                    ty: ort::value::TensorElementType::Float32,
                    ..
                }
            )
        };
        if !float(input.dtype()) {
            return Err(shape_err(
                &format!("input `{}`", input.name()),
                "a float32 tensor".into(),
                format!("{:?}", input.dtype()),
            ));
        }
        if let Some(aux) = &source.aux_output {
            if !session.outputs().iter().any(|o| o.name() == aux) {
                return Err(shape_err(
                    "aux_output",
                    format!("an output named `{aux}`"),
                    output_names(&session),
                ));
            }
        }
        let got_in = dims_of(input.dtype()).unwrap_or_default();
        let fits = |got: &[i64], want: &[i64]| {
            got.len() == want.len()
                && got
                    .iter()
                    .zip(want)
                    .all(|(g, w)| *g < 0 || *w < 0 || g == w)
        };
        if !fits(&got_in, &want_in) {
            return Err(shape_err(
                &format!("input `{}`", input.name()),
                fmt_dims(&want_in),
                fmt_dims(&got_in),
            ));
        }
        let output = match &source.output {
            Some(name) => session
                .outputs()
                .iter()
                .find(|o| o.name() == name)
                .ok_or_else(|| {
                    shape_err(
                        "output",
                        format!("an output named `{name}`"),
                        output_names(&session),
                    )
                })?,
            None => session
                .outputs()
                .first()
                .ok_or_else(|| shape_err("outputs", "1 or more".into(), "0".into()))?,
        };
        let want_out = [-1, source.classes.len() as i64, h, w];
        if !float(output.dtype()) {
            return Err(shape_err(
                &format!("output `{}`", output.name()),
                "a float32 tensor of logits".into(),
                format!("{:?}", output.dtype()),
            ));
        }
        let got_out = dims_of(output.dtype()).unwrap_or_default();
        // Spatial output size may be declared dynamic; the class count must match.
        let classes_ok = match got_out.as_slice() {
            [_, c, _, _] => *c < 0 || *c == want_out[1],
            _ => false,
        };
        if !classes_ok {
            return Err(shape_err(
                &format!(
                    "output `{}` (logits, one channel per class in `classes`)",
                    output.name()
                ),
                fmt_dims(&want_out),
                fmt_dims(&got_out),
            ));
        }
        let (input_name, output_name) = (input.name().to_string(), output.name().to_string());
        Ok(Self {
            source,
            session,
            input_name,
            output_name,
        })
    }

    /// Runs a batch `[n, 3, H, W]` (from [`crate::process::preprocess`]) and returns the logits
    /// and their shape `[n, C, h, w]`.
    pub fn run(&mut self, batch: &[f32], n: usize) -> Result<(Vec<f32>, [usize; 4]), InferError> {
        let mut shape = [0; 4];
        let mut all = Vec::new();
        self.run_map(batch, n, |logits, s| {
            shape = s;
            all.extend_from_slice(logits);
        })?;
        Ok((all, shape))
    }

    /// Runs a batch (borrowed, not copied) and calls `f(logits, [n, C, h, w])` for each image
    /// in order on its logits `[C, h, w]` where ONNX Runtime left them (no copy). Returns `f`'s
    /// results and the time of the session run alone.
    pub fn run_map<T>(
        &mut self,
        batch: &[f32],
        n: usize,
        mut f: impl FnMut(&[f32], [usize; 4]) -> T,
    ) -> Result<(Vec<T>, std::time::Duration), InferError> {
        let (w, h) = (
            self.source.input.width as usize,
            self.source.input.height as usize,
        );
        let run_err = |reason: Cause| InferError::Run {
            source_name: self.source.name.clone(),
            reason,
        };
        let tensor =
            TensorRef::from_array_view(([n, 3, h, w], batch)).map_err(|e| run_err(e.into()))?;
        let started = std::time::Instant::now();
        let outputs = self
            .session
            .run(ort::inputs![self.input_name.as_str() => tensor])
            .map_err(|e| run_err(e.into()))?;
        let took = started.elapsed();
        let value = outputs
            .get(&self.output_name)
            .ok_or_else(|| run_err(Cause::NoOutput(self.output_name.clone())))?;
        let (shape, data) = value
            .try_extract_tensor::<f32>()
            .map_err(|e| run_err(e.into()))?;
        let dims: Vec<usize> = shape.iter().map(|&d| d.max(0) as usize).collect();
        let [bn, c, oh, ow] = dims[..] else {
            return Err(run_err(Cause::OutputShape(dims)));
        };
        if bn != n || c != self.source.classes.len() || data.len() != bn * c * oh * ow {
            return Err(InferError::Shape {
                source_name: self.source.name.clone(),
                what: format!("output `{}` at run time", self.output_name),
                expected: format!("[{n}, {}, ..]", self.source.classes.len()),
                actual: format!("{dims:?}"),
            });
        }
        let size = c * oh * ow;
        // `data.len() == bn * c * oh * ow` (checked above): every image is there.
        let results = (0..n)
            .map(|i| {
                let image = data.get(i * size..(i + 1) * size).unwrap_or_default();
                f(image, [bn, c, oh, ow])
            })
            .collect();
        Ok((results, took))
    }
}
