"""``tls-assist sim setup``: make MetaDrive 0.4.3 run headless on an offline machine.

Each step says what it does and is skipped when already done, so running setup twice is a no-op:

1. the simulator package: ``pip install --no-deps metadrive-simulator==0.4.3`` and its dependencies except
   ``opencv-python`` (the project's ``opencv-python-headless`` provides ``cv2``; both at once clash);
2. the assets: the 0.4.3 wheel has none and downloads them from GitHub on the first start, which fails offline.
   The 0.3.0.1 wheel (on PyPI) bundles them; they are unpacked into the installed package and patched for 0.4.3:
   vehicle models copied to their 0.4 paths, the textures added after 0.3 generated (flat/noisy placeholders),
   a flat 16-bit terrain height field (value 2055, MetaDrive's terrain offset), and ``version.txt``;
3. headless rendering: Mesa EGL (Debian ``libegl1 libegl-mesa0 libgl1-mesa-dri``), installed with apt-get when
   missing and possible. The MSAA that llvmpipe refuses is switched off at run time by ``tls_assist.sim.world``.
"""

from __future__ import annotations

import ctypes.util
import glob
import importlib.util
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Callable

METADRIVE_VERSION = "0.4.3"
ASSET_WHEEL_VERSION = "0.3.0.1"
#: metadrive 0.4.3's requirements minus opencv-python (cv2 comes from opencv-python-headless)
METADRIVE_DEPS = [
    "requests", "gymnasium>=0.28", "numpy>=1.21.6", "matplotlib", "pygame", "yapf", "seaborn", "tqdm", "progressbar",
    "panda3d==1.10.13", "panda3d-gltf==0.13", "pillow", "lxml", "scipy", "psutil", "shapely", "filelock", "Pygments",
    "mediapy",
]
APT_PACKAGES = ["libegl1", "libegl-mesa0", "libgl1-mesa-dri"]
#: textures 0.4.3 loads that the 0.3.0.1 assets lack: (path under assets/textures, kind)
NEW_TEXTURES = [
    ("grass1/GroundGrassGreen002_COL_1K.jpg", "grass"),
    ("grass1/GroundGrassGreen002_NRM_1K.jpg", "normal"),
    ("grass2/grass_path_2_rough_1k.png", "rough"),
    ("grass2/grass_path_2_diff_1k.png", "grass"),
    ("grass2/grass_path_2_nor_gl_1k.png", "normal"),
    ("rock/brown_mud_leaves_01_diff_1k.png", "rock"),
    ("rock/brown_mud_leaves_01_nor_gl_1k.png", "normal"),
    ("rock/brown_mud_leaves_01_rough_1k.png", "rough"),
    ("asphalt/diff_2k.png", "asphalt"),
    ("asphalt/normal_2k.png", "normal"),
    ("asphalt/rough_2k.png", "rough"),
]
HEIGHTFIELD = "terrain/heightfield.png"
HEIGHTFIELD_VALUE = 2055
MARKER = ".tls_assist_patched"


def cache_dir() -> Path:
    return Path(os.environ.get("TLS_ASSIST_SIM_CACHE", Path.home() / ".cache" / "tls-assist" / "sim"))


def metadrive_dir() -> Path | None:
    spec = importlib.util.find_spec("metadrive")
    if spec is None or not spec.origin:
        return None
    return Path(spec.origin).parent


def installed_metadrive_version() -> str | None:
    root = metadrive_dir()
    if root is None or not (root / "version.py").exists():
        return None
    for line in (root / "version.py").read_text().splitlines():
        if line.startswith("VERSION"):
            return line.split("=", 1)[1].strip().strip("\"'")
    return None


def assets_ready(root: Path | None = None) -> bool:
    """What MetaDrive itself checks before downloading (version.txt, one grass texture) plus our patches."""
    root = root or metadrive_dir()
    if root is None:
        return False
    assets = root / "assets"
    try:
        version = (assets / "version.txt").read_text().strip()
    except OSError:
        return False
    return (version == METADRIVE_VERSION and (assets / "textures" / NEW_TEXTURES[0][0]).exists()
            and (assets / "textures" / HEIGHTFIELD).exists() and (assets / "models" / "lada").exists()
            and (assets / "models" / "traffic_light").exists())


def egl_missing() -> list[str]:
    """The Mesa EGL pieces not found on this machine (empty when headless rendering can work)."""
    missing = []
    if not ctypes.util.find_library("EGL"):
        missing.append("libegl1")
    if not (glob.glob("/usr/lib/*/libEGL_mesa.so*") or glob.glob("/usr/lib/libEGL_mesa.so*")
            or glob.glob("/usr/lib64/libEGL_mesa.so*")):
        missing.append("libegl-mesa0")
    if not (glob.glob("/usr/lib/*/dri/swrast_dri.so") or glob.glob("/usr/lib64/dri/swrast_dri.so")
            or glob.glob("/usr/lib/*/dri/libdril_dri.so")):
        missing.append("libgl1-mesa-dri")
    return missing


def is_ready() -> tuple[bool, str]:
    """(ready, reason): whether the simulator can start here; the reason names what is missing."""
    if sys.version_info >= (3, 12):
        return False, "MetaDrive 0.4.3 needs Python < 3.12"
    version = installed_metadrive_version()
    if version != METADRIVE_VERSION:
        return False, f"metadrive-simulator {METADRIVE_VERSION} is not installed (found {version}); run `tls-assist sim setup`"
    if importlib.util.find_spec("panda3d") is None:
        return False, "panda3d is not installed; run `tls-assist sim setup`"
    if not assets_ready():
        return False, "MetaDrive assets are missing or unpatched; run `tls-assist sim setup`"
    return True, "ready"


# --- steps ---------------------------------------------------------------------------------------------------

def _pip(args: list[str], say: Callable[[str], None]) -> None:
    cmd = [sys.executable, "-m", "pip", "install", "--disable-pip-version-check", "-q", *args]
    say("  $ " + " ".join(cmd))
    subprocess.run(cmd, check=True)


def step_package(say: Callable[[str], None]) -> None:
    version = installed_metadrive_version()
    missing_deps = [d for d in ("panda3d", "gltf", "gymnasium", "shapely", "scipy", "pygame")
                    if importlib.util.find_spec(d) is None]
    if version == METADRIVE_VERSION and not missing_deps:
        say(f"[1/3] metadrive-simulator {METADRIVE_VERSION}: already installed at {metadrive_dir()}")
        return
    say(f"[1/3] installing metadrive-simulator {METADRIVE_VERSION} (found {version}; missing modules: "
        f"{', '.join(missing_deps) or 'none'})")
    if version != METADRIVE_VERSION:
        _pip(["--no-deps", f"metadrive-simulator=={METADRIVE_VERSION}"], say)
    say("  (pip may warn that metadrive-simulator requires opencv-python: expected, opencv-python-headless "
        "provides cv2 and the two packages must not be installed together)")
    _pip(METADRIVE_DEPS, say)
    if importlib.util.find_spec("cv2") is None:
        _pip(["opencv-python-headless"], say)
    importlib.invalidate_caches()


def _asset_wheel(say: Callable[[str], None]) -> Path:
    cache = cache_dir()
    found = sorted(cache.glob(f"metadrive_simulator-{ASSET_WHEEL_VERSION}-*.whl"))
    if found:
        say(f"  asset wheel already cached: {found[0]}")
        return found[0]
    cache.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "pip", "download", "--disable-pip-version-check", "--no-deps",
           f"metadrive-simulator=={ASSET_WHEEL_VERSION}", "-d", str(cache)]
    say(f"  downloading the {ASSET_WHEEL_VERSION} wheel (62 MB) for its bundled assets: $ " + " ".join(cmd))
    subprocess.run(cmd, check=True)
    found = sorted(cache.glob(f"metadrive_simulator-{ASSET_WHEEL_VERSION}-*.whl"))
    if not found:
        raise RuntimeError(f"pip download left no metadrive_simulator-{ASSET_WHEEL_VERSION} wheel in {cache}")
    return found[0]


def _texture(kind: str, size: int = 512):
    import numpy as np

    rng = np.random.default_rng(0)
    if kind == "normal":
        return np.full((size, size, 3), (255, 128, 128), np.uint8)  # BGR of the flat normal (128, 128, 255)
    if kind == "rough":
        return np.full((size, size, 3), 200, np.uint8)
    base = {"grass": (40, 110, 60), "rock": (60, 80, 100), "asphalt": (70, 70, 70)}[kind]  # BGR
    noise = rng.normal(0, 10 if kind != "asphalt" else 6, (size, size, 1))
    return np.clip(np.array(base, np.float32) + noise, 0, 255).astype(np.uint8)


def step_assets(say: Callable[[str], None]) -> None:
    root = metadrive_dir()
    if root is None:
        raise RuntimeError("metadrive is not importable after step 1")
    if assets_ready(root):
        say(f"[2/3] assets: already in place and patched ({root / 'assets'})")
        return
    import cv2
    import numpy as np

    assets = root / "assets"
    say(f"[2/3] assets: unpacking the {ASSET_WHEEL_VERSION} wheel's assets into {assets} and patching them for "
        f"{METADRIVE_VERSION}")
    wheel = _asset_wheel(say)
    prefix = "metadrive/assets/"
    with zipfile.ZipFile(wheel) as zf:
        members = [m for m in zf.namelist() if m.startswith(prefix) and not m.endswith("/")]
        for member in members:
            target = assets / member[len(prefix):]
            target.parent.mkdir(parents=True, exist_ok=True)
            with zf.open(member) as src, open(target, "wb") as dst:
                shutil.copyfileobj(src, dst)
    say(f"  unpacked {len(members)} files")
    vehicles = assets / "models" / "vehicle"
    for sub in sorted(p for p in vehicles.iterdir() if p.is_dir()):
        dest = assets / "models" / sub.name
        if not dest.exists():
            shutil.copytree(sub, dest)
    say("  copied models/vehicle/<type> to models/<type> (0.4 paths)")
    for rel, kind in NEW_TEXTURES:
        path = assets / "textures" / rel
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(path), _texture(kind))
    say(f"  wrote placeholder textures added after 0.3 ({len(NEW_TEXTURES)} files)")
    height = assets / "textures" / HEIGHTFIELD
    height.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(height), np.full((2048, 2048), HEIGHTFIELD_VALUE, np.uint16))
    say(f"  wrote a flat 16-bit 2048x2048 terrain height field (value {HEIGHTFIELD_VALUE})")
    (assets / "version.txt").write_text(METADRIVE_VERSION + "\n")
    (assets / MARKER).write_text(f"assets of metadrive-simulator {ASSET_WHEEL_VERSION}, patched by tls-assist\n")
    say(f"  wrote assets/version.txt = {METADRIVE_VERSION} (MetaDrive will not try to download)")


def step_egl(say: Callable[[str], None]) -> bool:
    missing = egl_missing()
    if not missing:
        say("[3/3] headless rendering: Mesa EGL found (libEGL, libEGL_mesa, swrast DRI)")
        return True
    say(f"[3/3] headless rendering: missing {', '.join(missing)}")
    apt = shutil.which("apt-get")
    root = hasattr(os, "geteuid") and os.geteuid() == 0
    if apt and root:
        for cmd in (["apt-get", "update"], ["apt-get", "install", "-y", "--no-install-recommends", *APT_PACKAGES]):
            say("  $ " + " ".join(cmd))
            if subprocess.run(cmd, env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"}).returncode != 0:
                break
        if not egl_missing():
            return True
    say("  cannot install them here. Install them yourself, e.g. `sudo apt-get install "
        + " ".join(APT_PACKAGES) + "`; without them only physics-only runs (agents no-notice, oracle) work.")
    return False


def render_check(say: Callable[[str], None]) -> bool:
    """Start a tiny headless scene and render one frame (about 20-40 s on 2 cores)."""
    from tls_assist.sim.world import render_smoke_test

    say("[check] rendering one frame headless ...")
    try:
        shape, mean = render_smoke_test()
    except Exception as exc:  # noqa: BLE001 - report any failure of the renderer in words
        say(f"  FAILED: {type(exc).__name__}: {exc}")
        return False
    say(f"  ok: frame {shape[1]}x{shape[0]}, mean pixel {mean:.1f}")
    return True


def run_setup(say: Callable[[str], None] = print, check: bool = False) -> int:
    if sys.version_info >= (3, 12):
        say("MetaDrive 0.4.3 needs Python < 3.12; this is " + sys.version.split()[0])
        return 2
    try:
        step_package(say)
        step_assets(say)
    except (subprocess.CalledProcessError, RuntimeError, OSError, zipfile.BadZipFile) as exc:
        say(f"setup failed: {exc}")
        return 1
    egl_ok = step_egl(say)
    ready, why = is_ready()
    if not ready:
        say(f"not ready: {why}")
        return 1
    if check and egl_ok and not render_check(say):
        return 1
    say("sim setup done" + ("" if egl_ok else " (physics only: no EGL)"))
    return 0
