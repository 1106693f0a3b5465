//! MuJoCo 3.17.0 loaded at run time, so that `import probrl` needs no MuJoCo.
//!
//! The native module defines the MuJoCo functions that `mujoco-rs` calls (the list
//! below) as forwarders to the library loaded on the first MuJoCo task. Definitions in
//! the module's own objects come before `libmujoco.so` on the link line, so the linker
//! takes them and, linking `--as-needed`, records no dependency on `libmujoco.so.3.17.0`
//! (`python/tests/test_mujoco_import.py` checks both the import and the error in a
//! virtual environment whose `mujoco` is another version). A MuJoCo function that a
//! later change calls and this list lacks brings the dependency back, and that test
//! fails. The CLI links MuJoCo as usual.
//!
//! Where the library comes from, first found: `PROBRL_MUJOCO_LIB` (a path to
//! `libmujoco.so.3.17.0`), else the `mujoco` package that `probrl/__init__.py` finds
//! (without importing it) and reports through [`set_candidate`].
#![allow(unsafe_code)]

use std::ffi::{c_char, c_int};
use std::path::PathBuf;
use std::sync::{Mutex, OnceLock};

use mujoco_rs::mujoco_c::{
    mjData, mjLogConfig, mjModel, mjVERSION_HEADER, mjVFS, mjfLogHandler, mjrContext, mjrRect,
    mjvCamera, mjvOption, mjvPerturb, mjvScene,
};

/// The MuJoCo release the MuJoCo tasks are built and checked against.
const VERSION: &str = "3.17.0";

/// What `probrl/__init__.py` found: the `mujoco` package's version and its directory.
struct Candidate {
    version: Option<String>,
    dir: Option<PathBuf>,
}

static CANDIDATE: Mutex<Option<Candidate>> = Mutex::new(None);

/// Records the `mujoco` package the Python side found (`None`s: none installed).
pub fn set_candidate(version: Option<String>, dir: Option<PathBuf>) {
    *CANDIDATE.lock().unwrap_or_else(|e| e.into_inner()) = Some(Candidate { version, dir });
}

/// How to get the right MuJoCo, for every error message.
fn remedy() -> String {
    format!(
        "pip install \"probrl[mujoco]\" (or pip install mujoco=={VERSION}; a separate virtual \
         environment where another package needs another MuJoCo), or set PROBRL_MUJOCO_LIB to \
         a libmujoco.so.{VERSION}"
    )
}

/// The library file to load, or why there is none.
fn library_path() -> Result<PathBuf, String> {
    if let Some(path) = std::env::var_os("PROBRL_MUJOCO_LIB") {
        return Ok(PathBuf::from(path));
    }
    let candidate = CANDIDATE.lock().unwrap_or_else(|e| e.into_inner());
    match candidate.as_ref() {
        Some(Candidate {
            version: Some(version),
            dir: Some(dir),
        }) if version == VERSION => Ok(dir.join(format!("libmujoco.so.{VERSION}"))),
        Some(Candidate {
            version: Some(version),
            ..
        }) => Err(format!(
            "the MuJoCo tasks need mujoco=={VERSION}, and this environment has mujoco \
             {version}: {}",
            remedy()
        )),
        _ => Err(format!(
            "the MuJoCo tasks need mujoco=={VERSION}, which is not installed: {}",
            remedy()
        )),
    }
}

/// Declares the forwarded functions once: the table of pointers, its loading, and one
/// `#[no_mangle]` forwarder per function.
macro_rules! forwarded {
    ($($name:ident($($arg:ident: $ty:ty),*) $(-> $ret:ty)?;)*) => {
        /// Pointers to the loaded library's functions.
        #[allow(non_snake_case)]
        struct Functions {
            $($name: unsafe extern "C" fn($($ty),*) $(-> $ret)?,)*
            /// Kept open for the process's lifetime.
            _library: libloading::Library,
        }

        impl Functions {
            fn open(path: &std::path::Path) -> Result<Self, String> {
                // SAFETY: loading MuJoCo runs only its library initialisers.
                let library = unsafe { libloading::Library::new(path) }
                    .map_err(|e| format!("cannot load {}: {e}: {}", path.display(), remedy()))?;
                // SAFETY: each symbol is looked up with the signature of MuJoCo 3.17.0's
                // header (mujoco-rs's bindings), and the version is checked below.
                let functions = unsafe {
                    Functions {
                        $($name: *library
                            .get::<unsafe extern "C" fn($($ty),*) $(-> $ret)?>(
                                concat!(stringify!($name), "\0").as_bytes(),
                            )
                            .map_err(|e| format!("{}: {e}: {}", path.display(), remedy()))?,)*
                        _library: library,
                    }
                };
                // SAFETY: `mj_version` only returns a constant.
                let found = unsafe { (functions.mj_version)() };
                if found as u32 != mjVERSION_HEADER {
                    return Err(format!(
                        "{} is MuJoCo {}.{}.{}, and the MuJoCo tasks need {VERSION}: {}",
                        path.display(),
                        found / 1_000_000,
                        found / 1000 % 1000,
                        found % 1000,
                        remedy()
                    ));
                }
                Ok(functions)
            }
        }

        $(
            /// Forwards to the loaded MuJoCo library's function of this name.
            ///
            /// # Safety
            /// As MuJoCo's own function; [`load`] must have succeeded first.
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn $name($($arg: $ty),*) $(-> $ret)? {
                // SAFETY: the caller's contract is MuJoCo's for this function.
                unsafe { (loaded().$name)($($arg),*) }
            }
        )*
    };
}

forwarded! {
    mj_version() -> c_int;
    mj_loadXML(filename: *const c_char, vfs: *const mjVFS, error: *mut c_char, error_sz: c_int) -> *mut mjModel;
    mj_deleteModel(m: *mut mjModel);
    mj_makeData(m: *const mjModel) -> *mut mjData;
    mj_copyData(dest: *mut mjData, m: *const mjModel, src: *const mjData) -> *mut mjData;
    mj_deleteData(d: *mut mjData);
    mj_resetData(m: *const mjModel, d: *mut mjData);
    mj_forward(m: *const mjModel, d: *mut mjData);
    mj_step(m: *const mjModel, d: *mut mjData);
    mj_rnePostConstraint(m: *const mjModel, d: *mut mjData);
    mj_name2id(m: *const mjModel, type_: c_int, name: *const c_char) -> c_int;
    mju_setLogHandler(handler: mjfLogHandler) -> mjfLogHandler;
    mju_getLogConfig() -> mjLogConfig;
    mju_setLogConfig(config: mjLogConfig);
    // Rendering (mujoco-rs's offscreen renderer).
    mjv_defaultCamera(cam: *mut mjvCamera);
    mjv_defaultOption(opt: *mut mjvOption);
    mjv_defaultPerturb(pert: *mut mjvPerturb);
    mjv_defaultScene(scn: *mut mjvScene);
    mjv_makeScene(m: *const mjModel, scn: *mut mjvScene, maxgeom: c_int);
    mjv_freeScene(scn: *mut mjvScene);
    mjv_updateScene(m: *const mjModel, d: *mut mjData, opt: *const mjvOption, pert: *const mjvPerturb, cam: *mut mjvCamera, catmask: c_int, scn: *mut mjvScene);
    mjr_defaultContext(con: *mut mjrContext);
    mjr_makeContext(m: *const mjModel, con: *mut mjrContext, fontscale: c_int);
    mjr_freeContext(con: *mut mjrContext);
    mjr_changeFont(fontscale: c_int, con: *mut mjrContext);
    mjr_setBuffer(framebuffer: c_int, con: *mut mjrContext);
    mjr_render(viewport: mjrRect, scn: *mut mjvScene, con: *const mjrContext);
    mjr_readPixels(rgb: *mut u8, depth: *mut f32, viewport: mjrRect, con: *const mjrContext);
}

static FUNCTIONS: OnceLock<Result<Functions, String>> = OnceLock::new();

/// The loaded functions; only reached after [`load`] succeeded (every MuJoCo task
/// runs it first), so the other branch ends the process with the reason.
fn loaded() -> &'static Functions {
    match FUNCTIONS.get() {
        Some(Ok(functions)) => functions,
        _ => {
            eprintln!("probrl: a MuJoCo function was called before MuJoCo was loaded");
            std::process::abort()
        }
    }
}

/// Loads MuJoCo on the first call (the env crate's loader hook); later calls return
/// the first outcome.
pub fn load() -> Result<(), String> {
    FUNCTIONS
        .get_or_init(|| library_path().and_then(|path| Functions::open(&path)))
        .as_ref()
        .map(|_| ())
        .map_err(Clone::clone)
}
