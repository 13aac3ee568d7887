//! Provides the native dependencies on a fresh machine: libtorch, built
//! from the PyPI torch wheel (never downloaded from anywhere else),
//! libmujoco from the PyPI mujoco wheel, and OpenCV with libclang, from
//! Debian.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};

use crate::run_cmd;

/// The torch release `tch` 0.26 is built against.
const TORCH_VERSION: &str = "2.13.0";
/// CUDA runtime and profiler libraries `libtorch_cpu.so` links (used only
/// for device probing), at the versions the torch wheel names.
const CUDA_RUNTIME: &str = "nvidia-cuda-runtime==13.0.96";
const CUDA_CUPTI: &str = "nvidia-cuda-cupti==13.0.85";
/// Debian packages for the `opencv` crate.
const APT_PACKAGES: [&str; 3] = ["libopencv-dev", "clang", "libclang-dev"];

/// The FCI simulation server the Franka backend is tested against.
const FRANKA_SIM: &str = "franka-sim==1.1.7";

/// franka-sim from PyPI in a virtual environment under `.cache/franka-sim`
/// (made once): the server the Franka backend's tests drive. Returns its
/// Python.
pub fn franka_sim(root: &Path) -> Result<PathBuf> {
    python_env(
        &root.join(".cache/franka-sim"),
        "franka_sim, mujoco",
        &[FRANKA_SIM],
        "MuJoCo physics, about 60 MB",
    )
}

/// A virtual environment at `venv` whose Python imports `imports`: made
/// and filled with `packages` from PyPI when it does not (once); returns
/// its Python.
fn python_env(venv: &Path, imports: &str, packages: &[&str], size: &str) -> Result<PathBuf> {
    let python = venv.join("bin/python");
    let works = |p: &Path| {
        Command::new(p)
            .args(["-c", &format!("import {imports}")])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    if works(&python) {
        return Ok(python);
    }
    python_venv(venv)?;
    let mut pip = Command::new(&python);
    pip.args(["-m", "pip", "install", "-q", "--disable-pip-version-check"])
        .args(packages);
    run_cmd(pip, &format!("pip install {} ({size})", packages.join(" ")))?;
    if !works(&python) {
        bail!(
            "{} installed into {} but `import {imports}` fails",
            packages.join(" "),
            venv.display()
        );
    }
    Ok(python)
}

/// What the Python package's build and tests take from PyPI (pinned).
const PY_TOOLS: [&str; 3] = ["maturin==1.16.0", "pytest==9.2.0", "numpy==2.4.6"];

/// A virtual environment with maturin, pytest and NumPy for the Python
/// package (`cargo xtask wheel`, its tests in `cargo xtask test`), made in
/// `.cache/kspace-py` once; returns its Python.
pub fn python_tools(root: &Path) -> Result<PathBuf> {
    python_env(
        &root.join(".cache/kspace-py"),
        "maturin, pytest, numpy",
        &PY_TOOLS,
        "about 30 MB",
    )
}

/// Makes (or empties) a virtual environment at `venv`, installing
/// Debian's python3-venv first where the interpreter lacks it.
fn python_venv(venv: &Path) -> Result<()> {
    let has_venv = Command::new("python3")
        .args(["-c", "import ensurepip, venv"])
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !has_venv {
        let mut install = Command::new("apt-get");
        install.env("DEBIAN_FRONTEND", "noninteractive").args([
            "install",
            "-y",
            "-qq",
            "--no-install-recommends",
            "python3-venv",
        ]);
        run_cmd(install, "apt-get install python3-venv")?;
    }
    let mut mk = Command::new("python3");
    mk.arg("-m").arg("venv").arg("--clear").arg(venv);
    run_cmd(mk, &format!("python3 -m venv {}", venv.display()))
}

/// Debian's Chromium and ChromeDriver for the page's browser test
/// (`crates/planner-app/tests/ui.rs`): installed when missing and this
/// runs as root, else the command to run is named.
pub fn browser() -> Result<()> {
    if Path::new("/usr/bin/chromium").exists() && Path::new("/usr/bin/chromedriver").exists() {
        return Ok(());
    }
    apt_install(
        &["chromium", "chromium-driver"],
        "the page's browser test needs Chromium and ChromeDriver",
    )
}

/// Installs Debian `packages` when running as root; otherwise fails with
/// `missing` and the command to run.
fn apt_install(packages: &[&str], missing: &str) -> Result<()> {
    let is_root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| o.stdout.starts_with(b"0"));
    if !is_root {
        bail!(
            "{missing}; install them with\n  sudo apt-get install -y --no-install-recommends {}",
            packages.join(" ")
        );
    }
    let mut update = Command::new("apt-get");
    update.args(["update", "-qq"]);
    run_cmd(update, "apt-get update")?;
    let mut install = Command::new("apt-get");
    install
        .env("DEBIAN_FRONTEND", "noninteractive")
        .args(["install", "-y", "-qq", "--no-install-recommends"])
        .args(packages);
    run_cmd(install, &format!("apt-get install {}", packages.join(" ")))
}

/// Everything the workspace needs to build and run.
pub fn all(root: &Path) -> Result<PathBuf> {
    opencv()?;
    mujoco(root)?;
    libtorch(root)
}

/// Downloads the binary wheels `specs` for CPython 3.11 on any of
/// `platforms`, without their dependencies, into `wheels`.
fn pip_download(wheels: &Path, specs: &[&str], platforms: &[&str], what: &str) -> Result<()> {
    let mut pip = Command::new("python3");
    pip.args([
        "-m",
        "pip",
        "download",
        "--quiet",
        "--no-deps",
        "--only-binary=:all:",
        "--python-version",
        "3.11",
    ]);
    for p in platforms {
        pip.args(["--platform", p]);
    }
    pip.arg("-d").arg(wheels).args(specs);
    run_cmd(pip, what)
}

/// The MuJoCo release the `mujoco-rs` bindings (5.0) are made for.
const MUJOCO_VERSION: &str = "3.9.0";

/// libmujoco for the soft arm, unpacked once from the PyPI wheel into
/// `.cache/mujoco`: `lib/` (with the `libmujoco.so` link the bindings'
/// build script looks for), `include/` and `plugin/` (the elasticity
/// plugin among them). `MUJOCO_DYNAMIC_LINK_DIR` in `.cargo/config.toml`
/// points at `lib/`.
fn mujoco(root: &Path) -> Result<PathBuf> {
    let dir = root.join(".cache/mujoco");
    let lib = dir.join("lib/libmujoco.so");
    if lib.exists() {
        return Ok(dir);
    }
    let wheels = root.join(".cache/wheels");
    std::fs::create_dir_all(&wheels)
        .with_context(|| format!("cannot create {}", wheels.display()))?;
    let wheel = format!("mujoco=={MUJOCO_VERSION}");
    pip_download(
        &wheels,
        &[wheel.as_str()],
        &["manylinux_2_28_x86_64"],
        &format!("pip download {wheel} (about 7 MB)"),
    )?;
    let staging = dir.with_extension("partial");
    if staging.exists() {
        std::fs::remove_dir_all(&staging)
            .with_context(|| format!("cannot clear {}", staging.display()))?;
    }
    let script = r#"
import glob, os, shutil, sys, zipfile
wheels, out, version = sys.argv[1], sys.argv[2], sys.argv[3]
path = sorted(glob.glob(os.path.join(wheels, 'mujoco-' + version + '-*.whl')))[-1]
with zipfile.ZipFile(path) as z:
    for name in z.namelist():
        if name.endswith('/'):
            continue
        if name == 'mujoco/libmujoco.so.' + version:
            target = 'lib/' + os.path.basename(name)
        elif name.startswith('mujoco/include/') or name.startswith('mujoco/plugin/'):
            target = name[len('mujoco/'):]
        else:
            continue
        dest = os.path.join(out, target)
        os.makedirs(os.path.dirname(dest), exist_ok=True)
        with z.open(name) as src, open(dest, 'wb') as dst:
            shutil.copyfileobj(src, dst)
os.symlink('libmujoco.so.' + version, os.path.join(out, 'lib', 'libmujoco.so'))
"#;
    let mut extract = Command::new("python3");
    extract
        .arg("-c")
        .arg(script)
        .arg(&wheels)
        .arg(&staging)
        .arg(MUJOCO_VERSION);
    run_cmd(extract, "extract libmujoco from the wheel")?;
    if dir.exists() {
        std::fs::remove_dir_all(&dir)?;
    }
    std::fs::rename(&staging, &dir)
        .with_context(|| format!("cannot move libmujoco into {}", dir.display()))?;
    eprintln!("xtask: MuJoCo {MUJOCO_VERSION} ready in {}", dir.display());
    Ok(dir)
}

fn opencv() -> Result<()> {
    let have_opencv = Command::new("pkg-config")
        .args(["--exists", "opencv4"])
        .status()
        .is_ok_and(|s| s.success());
    let have_clang = Path::new("/usr/lib/llvm-14/lib/libclang.so").exists()
        || Command::new("sh")
            // libclang.so itself: libclang-cpp (which other packages
            // bring) is not what the opencv crate's bindgen loads.
            .args(["-c", "ls /usr/lib/llvm-*/lib/libclang.so* >/dev/null 2>&1"])
            .status()
            .is_ok_and(|s| s.success());
    if have_opencv && have_clang {
        return Ok(());
    }
    apt_install(&APT_PACKAGES, "OpenCV and libclang are missing")
}

/// The libtorch folder: `$LIBTORCH` (cargo's `[env]` points it at
/// `.cache/libtorch` unless the user set their own). A user's own libtorch
/// is used as it is; the project's is built when missing.
fn libtorch(root: &Path) -> Result<PathBuf> {
    let default = root.join(".cache/libtorch");
    let dir = std::env::var_os("LIBTORCH").map_or_else(|| default.clone(), PathBuf::from);
    let dir = if dir.is_relative() {
        root.join(dir)
    } else {
        dir
    };
    if dir.join("lib/libtorch_cpu.so").exists() {
        return Ok(dir);
    }
    if dir != default {
        bail!(
            "LIBTORCH={} has no lib/libtorch_cpu.so; unset LIBTORCH to let `cargo xtask setup` build one",
            dir.display()
        );
    }
    build_libtorch(root, &dir)?;
    Ok(dir)
}

fn build_libtorch(root: &Path, dir: &Path) -> Result<()> {
    let wheels = root.join(".cache/wheels");
    std::fs::create_dir_all(&wheels)
        .with_context(|| format!("cannot create {}", wheels.display()))?;
    let torch = format!("torch=={TORCH_VERSION}");
    pip_download(
        &wheels,
        &[torch.as_str(), CUDA_RUNTIME, CUDA_CUPTI],
        &[
            "manylinux_2_28_x86_64",
            "manylinux_2_25_x86_64",
            "manylinux_2_17_x86_64",
        ],
        &format!("pip download {torch} {CUDA_RUNTIME} {CUDA_CUPTI} (about 540 MB)"),
    )?;

    let staging = dir.with_extension("partial");
    if staging.exists() {
        std::fs::remove_dir_all(&staging)
            .with_context(|| format!("cannot clear {}", staging.display()))?;
    }
    std::fs::create_dir_all(staging.join("lib"))?;
    // Extract only what a CPU build needs: headers, cmake files, the CPU
    // libraries; and the two CUDA libraries libtorch_cpu.so names.
    let script = r#"
import glob, os, shutil, sys, zipfile
wheels, out = sys.argv[1], sys.argv[2]
def pick(pattern, keep):
    path = sorted(glob.glob(os.path.join(wheels, pattern)))[-1]
    with zipfile.ZipFile(path) as z:
        for name in z.namelist():
            target = keep(name)
            if target is None or name.endswith('/'):
                continue
            dest = os.path.join(out, target)
            os.makedirs(os.path.dirname(dest), exist_ok=True)
            with z.open(name) as src, open(dest, 'wb') as dst:
                shutil.copyfileobj(src, dst)
libs = {'libtorch_cpu.so', 'libc10.so', 'libgomp.so.1'}
def torch(name):
    if name.startswith('torch/include/') or name.startswith('torch/share/cmake/'):
        return name[len('torch/'):]
    if name.startswith('torch/lib/') and os.path.basename(name) in libs:
        return 'lib/' + os.path.basename(name)
    return None
pick('torch-*.whl', torch)
cuda = {'libcudart.so.13', 'libcupti.so.13'}
for w in ('nvidia_cuda_runtime-*.whl', 'nvidia_cuda_cupti-*.whl'):
    pick(w, lambda n: 'lib/' + os.path.basename(n) if os.path.basename(n) in cuda else None)
"#;
    let mut extract = Command::new("python3");
    extract.arg("-c").arg(script).arg(&wheels).arg(&staging);
    run_cmd(extract, "extract libtorch (CPU) from the wheels")?;

    // The wheel's libtorch.so needs libtorch_cuda.so; torch-sys links
    // -ltorch, so provide an empty libtorch.so that pulls in the CPU parts.
    let stub_c = staging.join("stub.c");
    std::fs::write(
        &stub_c,
        "/* libtorch.so stand-in: the CPU library carries everything */\n",
    )?;
    let lib = staging.join("lib");
    let mut cc = Command::new(std::env::var_os("CC").unwrap_or_else(|| "cc".into()));
    cc.arg("-shared")
        .arg("-o")
        .arg(lib.join("libtorch.so"))
        .arg(&stub_c)
        .arg("-Wl,--no-as-needed")
        .arg(format!("-L{}", lib.display()))
        .args(["-ltorch_cpu", "-lc10", "-Wl,-rpath,$ORIGIN"]);
    run_cmd(cc, "link the libtorch.so stand-in")?;
    std::fs::remove_file(&stub_c)?;
    std::fs::write(
        staging.join("build-version"),
        format!("{TORCH_VERSION}+cpu\n"),
    )?;
    if dir.exists() {
        std::fs::remove_dir_all(dir)?;
    }
    std::fs::rename(&staging, dir)
        .with_context(|| format!("cannot move libtorch into {}", dir.display()))?;
    eprintln!(
        "xtask: libtorch {TORCH_VERSION} (CPU) ready in {}",
        dir.display()
    );
    Ok(())
}

/// librealsense from the PyPI wheel (Debian 12 has none).
const PYREALSENSE: &str = "pyrealsense2==2.56.5.9235";
/// patchelf from PyPI (a static binary in the wheel).
const PATCHELF: &str = "patchelf==0.19.3.0";
/// The soname `realsense-sys` 2.56 links.
const REALSENSE_SONAME: &str = "librealsense2.so.2.56";

/// librealsense2 for feature `realsense`, made once under
/// `.cache/librealsense`: the `pyrealsense2` wheel carries librealsense
/// statically inside its CPython extension, which also references CPython
/// symbols it only uses when imported into Python. The extension is copied
/// as `librealsense2.so.2.56`, a stand-in library defines those symbols
/// (never called), patchelf names it NEEDED and sets the soname, and a
/// `realsense2.pc` lets realsense-sys find it. Returns the pkg-config
/// folder.
pub fn librealsense(root: &Path) -> Result<PathBuf> {
    let dir = root.join(".cache/librealsense");
    let pc_dir = dir.join("lib/pkgconfig");
    if pc_dir.join("realsense2.pc").exists() && dir.join("lib").join(REALSENSE_SONAME).exists() {
        return Ok(pc_dir);
    }
    let have_libusb = Command::new("sh")
        .args(["-c", "ldconfig -p | grep -q 'libusb-1.0.so.0 '"])
        .status()
        .is_ok_and(|s| s.success());
    if !have_libusb {
        let mut install = Command::new("apt-get");
        install.env("DEBIAN_FRONTEND", "noninteractive").args([
            "install",
            "-y",
            "-qq",
            "--no-install-recommends",
            "libusb-1.0-0",
        ]);
        run_cmd(install, "apt-get install libusb-1.0-0")?;
    }
    let wheels = root.join(".cache/wheels");
    let mut dl = Command::new("python3");
    dl.args([
        "-m",
        "pip",
        "download",
        "-q",
        "--disable-pip-version-check",
        "--no-deps",
        "--only-binary=:all:",
        "--python-version",
        "3.11",
        "--platform",
        "manylinux1_x86_64",
        "-d",
    ])
    .arg(&wheels)
    .args([PYREALSENSE, PATCHELF]);
    run_cmd(
        dl,
        &format!("pip download {PYREALSENSE} {PATCHELF} (about 12 MB)"),
    )?;

    let staging = dir.with_extension("partial");
    if staging.exists() {
        std::fs::remove_dir_all(&staging)?;
    }
    let lib = staging.join("lib");
    std::fs::create_dir_all(lib.join("pkgconfig"))?;
    let script = r#"
import glob, os, shutil, stat, sys, zipfile
wheels, out = sys.argv[1], sys.argv[2]
def one(pattern, member, dest, mode):
    path = sorted(glob.glob(os.path.join(wheels, pattern)))[-1]
    with zipfile.ZipFile(path) as z:
        name = [n for n in z.namelist() if n.endswith(member)][0]
        with z.open(name) as src, open(dest, 'wb') as dst:
            shutil.copyfileobj(src, dst)
    os.chmod(dest, mode)
one('pyrealsense2-*.whl', '/pyrealsense2.cpython-311-x86_64-linux-gnu.so',
    os.path.join(out, 'lib', 'librealsense2.so.2.56'), 0o755)
one('patchelf-*.whl', '/scripts/patchelf', os.path.join(out, 'patchelf'), 0o755)
"#;
    let mut extract = Command::new("python3");
    extract.arg("-c").arg(script).arg(&wheels).arg(&staging);
    run_cmd(extract, "extract librealsense and patchelf from the wheels")?;
    let so = lib.join(REALSENSE_SONAME);

    // The CPython symbols the extension references.
    let nm = Command::new("nm")
        .args(["-D", "--undefined-only"])
        .arg(&so)
        .output()
        .context("running nm (binutils)")?;
    if !nm.status.success() {
        bail!("nm -D {} failed", so.display());
    }
    let mut symbols: Vec<String> = String::from_utf8_lossy(&nm.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().last())
        .map(|s| s.split('@').next().unwrap_or(s).to_owned())
        .filter(|s| s.starts_with("Py") || s.starts_with("_Py"))
        .collect();
    symbols.sort();
    symbols.dedup();
    let mut stub = String::from(
        "/* CPython symbols pyrealsense2's extension references; librealsense's\n   C API never touches them. */\n",
    );
    for s in &symbols {
        stub.push_str(&format!("char {s}[64] __attribute__((aligned(16)));\n"));
    }
    let stub_c = staging.join("pystub.c");
    std::fs::write(&stub_c, stub)?;
    let mut cc = Command::new(std::env::var_os("CC").unwrap_or_else(|| "cc".into()));
    cc.args(["-shared", "-fPIC", "-Wl,-soname,libkspace_pystub.so", "-o"])
        .arg(lib.join("libkspace_pystub.so"))
        .arg(&stub_c);
    run_cmd(
        cc,
        &format!("link the CPython stand-in ({} symbols)", symbols.len()),
    )?;
    let patchelf = staging.join("patchelf");
    for args in [
        vec!["--set-soname", REALSENSE_SONAME],
        vec!["--add-needed", "libkspace_pystub.so"],
        vec!["--set-rpath", "$ORIGIN"],
    ] {
        let mut p = Command::new(&patchelf);
        p.args(&args).arg(&so);
        run_cmd(p, &format!("patchelf {}", args.join(" ")))?;
    }
    std::os::unix::fs::symlink(REALSENSE_SONAME, lib.join("librealsense2.so"))?;
    std::fs::remove_file(&stub_c)?;
    std::fs::remove_file(&patchelf)?;
    std::fs::write(
        lib.join("pkgconfig/realsense2.pc"),
        format!(
            "prefix={}\nlibdir=${{prefix}}/lib\nincludedir=${{prefix}}/include\n\nName: realsense2\nDescription: librealsense 2.56.5 from the {PYREALSENSE} wheel\nVersion: 2.56.5\nLibs: -L${{libdir}} -lrealsense2\nCflags:\n",
            dir.display()
        ),
    )?;
    if dir.exists() {
        std::fs::remove_dir_all(&dir)?;
    }
    std::fs::rename(&staging, &dir)
        .with_context(|| format!("cannot move librealsense into {}", dir.display()))?;
    eprintln!("xtask: librealsense 2.56.5 ready in {}", dir.display());
    Ok(pc_dir)
}
