"""Scene appearance — the table's material and texture, and the lighting; recorded with every result.

An :class:`Appearance` names a table preset, a lighting preset and a seed; :func:`apply_appearance` writes it
into an ``mujoco.MjSpec`` before compiling. Textures are generated with numpy and handed to MjSpec as texture
data; nothing is read from or written to disk.

Table presets (:data:`TABLE_PRESETS`):

* ``"cornell_white"`` — matte near-white (0.93 grey, specular 0.02, no texture, no reflectance), like the white
  backgrounds of the Cornell grasping dataset and the plain light tables of Jacquard-style and most lab set-ups.
  Every shipped benchmark protocol uses it (the ``"plain"`` appearance below).
* ``"wood"`` — a procedural, tileable light-oak plank texture (0.5 m tile). It is the same texture for every
  seed.
* ``"random"`` — a seeded random colour with a seeded pattern (flat, noise, checker or stripes), repeat and
  gloss, and a random grey floor.

Lighting presets (:data:`LIGHTING_PRESETS`):

* ``"overhead"`` — one directional light from nearly straight above (slightly tilted, so objects cast short
  shadows), plus a weak camera headlight.
* ``"soft"`` — four dim, shadowless directional lights from the diagonals at 55° elevation and more ambient
  light.
* ``"random"`` — a seeded number (1-3) of directional lights from random directions above the table, with
  random intensity, tint and shadows, and random ambient light.

The seed only matters for the ``"random"`` presets; the table and the lighting draw from independent streams
(``default_rng([seed, 0])`` and ``default_rng([seed, 1])``), so changing one preset leaves the other
unchanged. A run compiles its scene once, so one seed is one look for the whole run (a ``"random"`` appearance is
*a* random look, not a new one per scene).

Which appearance a benchmark uses is a setting of its protocol, never a silent default: an RGB network can lift
most objects on a plain table and few on the wood grain, while depth-only policies see the same depth either way.
Every shipped protocol (``grasp_sim/resources/protocols/``) states ``[appearance] table = "cornell_white",
lighting = "soft"`` (:data:`PLAIN`), and sweeps take ``appearance = [...]`` as a grid axis
(:mod:`grasp_sim.bench.sweep`).

``Appearance()`` itself — what a protocol file of one's own without ``[appearance]`` and ``SceneConfig()`` get —
is the same plain table under soft light. The dataset generator never uses this default: it draws a look per
block of scenes from these presets (``--appearance varied``), or renders one named appearance for all, such as
the wood table under soft light that ``sim_v1`` and the shipped networks were made with
(:data:`grasp_sim.data.generate.DATASET_APPEARANCE_NAME`). ``tests/test_appearance.py`` checks both.
"""

from __future__ import annotations

import colorsys
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import mujoco  # MUJOCO_GL (headless rendering) is set by grasp_sim/__init__.py, which runs first
import numpy as np

from grasp_sim.errors import UnknownNameError, lookup

__all__ = [
    "Appearance",
    "SurfaceLook",
    "LightLook",
    "LightingLook",
    "TABLE_PRESETS",
    "LIGHTING_PRESETS",
    "APPEARANCES",
    "PLAIN",
    "get_appearance",
    "table_look",
    "lighting_look",
    "apply_appearance",
    "export_textures",
]

RGB = tuple[float, float, float]


# ------------------------------------------------------------------------------------------------- looks
@dataclass(frozen=True, eq=False)
class SurfaceLook:
    """A material: ``rgba`` (multiplies the texture), gloss, and an optional (H, W, 3) uint8 texture.

    ``texrepeat`` is the number of texture tiles per metre (MuJoCo ``texuniform``).
    """

    rgba: tuple[float, float, float, float]
    specular: float = 0.0
    shininess: float = 0.0
    reflectance: float = 0.0
    texture: np.ndarray | None = None
    texrepeat: tuple[float, float] = (1.0, 1.0)


@dataclass(frozen=True)
class LightLook:
    """A directional light: ``direction`` (world, pointing from the light to the scene), colours in [0, 1]."""

    direction: tuple[float, float, float]
    diffuse: RGB
    specular: RGB = (0.1, 0.1, 0.1)
    castshadow: bool = True


@dataclass(frozen=True)
class LightingLook:
    """All lights of a scene, plus MuJoCo's headlight (which sits at the rendering camera)."""

    lights: tuple[LightLook, ...]
    headlight_ambient: RGB
    headlight_diffuse: RGB
    headlight_specular: RGB = (0.0, 0.0, 0.0)


# ------------------------------------------------------------------------------------------ texture maker
def _periodic_noise(
    rng: np.random.Generator, shape: tuple[int, int], sigma_px: tuple[float, float]
) -> np.ndarray:
    """Tileable smooth noise with zero mean and unit std: white noise blurred by a Gaussian.

    ``sigma_px = (rows, cols)`` is the blur's standard deviation in texels.

    The blur is applied in the Fourier domain, so the result wraps around seamlessly in both directions.
    """
    white = rng.standard_normal(shape)
    fy = np.fft.fftfreq(shape[0])[:, None]
    fx = np.fft.rfftfreq(shape[1])[None, :]
    gain = np.exp(-2.0 * math.pi**2 * ((fy * sigma_px[0]) ** 2 + (fx * sigma_px[1]) ** 2))
    out = np.fft.irfft2(np.fft.rfft2(white) * gain, s=shape)
    out -= out.mean()
    return out / max(float(out.std()), 1e-12)


def _to_uint8(rgb: np.ndarray) -> np.ndarray:
    return np.clip(np.round(rgb * 255.0), 0, 255).astype(np.uint8)


_WOOD_SEED = 7  # the wood texture is fixed: one "wood" look for every Appearance seed


@functools.lru_cache(maxsize=1)
def _wood_texture(size: int = 512, planks: int = 4) -> np.ndarray:
    """Light-oak planks running along the texture's columns (u); tileable. (size, size, 3) uint8."""
    rng = np.random.default_rng(_WOOD_SEED)
    v = np.arange(size)[:, None] / size  # across the grain, [0, 1)
    plank = np.floor(v * planks).astype(int)  # (size, 1) plank index of each row
    warp = _periodic_noise(rng, (size, size), (size / 10.0, size / 6.0))  # slow meander of the grain
    fibres = _periodic_noise(rng, (size, size), (0.8, size / 12.0))  # thin streaks along the grain
    phase = rng.uniform(0.0, 1.0, planks)[plank]
    rings = 0.5 + 0.5 * np.sin(2.0 * math.pi * (planks * 9.0 * v + phase + 0.35 * warp))
    rings = rings**3  # thin dark latewood lines on a light background
    tone = rng.uniform(-0.08, 0.08, planks)[plank]  # plank-to-plank colour variation
    m = np.clip(0.45 * rings + 0.10 * fibres + tone + 0.2, 0.0, 1.0)[..., None]
    light, dark = np.array([0.80, 0.62, 0.42]), np.array([0.52, 0.34, 0.19])
    rgb = light * (1.0 - m) + dark * m
    seam = (v * size) % (size / planks) < 2.0  # a dark 2-texel seam between planks
    rgb = np.where(seam[..., None], rgb * 0.6, rgb)
    tex = _to_uint8(rgb)
    tex.setflags(write=False)
    return tex


def _random_pattern(rng: np.random.Generator, size: int = 256) -> tuple[np.ndarray, str]:
    """A seeded random two-colour texture; returns ((size, size, 3) uint8, pattern name)."""
    h, s, val = rng.uniform(0.0, 1.0), rng.uniform(0.05, 0.8), rng.uniform(0.25, 0.95)
    base = np.array(colorsys.hsv_to_rgb(h, s, val))
    other = np.array(
        colorsys.hsv_to_rgb(
            (h + rng.uniform(-0.08, 0.08)) % 1.0, s * rng.uniform(0.5, 1.0), val * rng.uniform(0.6, 0.9)
        )
    )
    pattern = str(rng.choice(["flat", "noise", "checker", "stripes"]))
    yy, xx = np.mgrid[0:size, 0:size] / size
    if pattern == "flat":
        m = np.zeros((size, size))
    elif pattern == "noise":
        m = np.clip(0.5 + 0.25 * _periodic_noise(rng, (size, size), (rng.uniform(1.0, 8.0),) * 2), 0.0, 1.0)
    elif pattern == "checker":
        n = int(rng.integers(2, 9))
        m = ((np.floor(xx * n) + np.floor(yy * n)) % 2).astype(float)
    else:  # stripes
        n = int(rng.integers(2, 17))
        m = (np.sin(2.0 * math.pi * n * (xx if rng.random() < 0.5 else yy)) > 0).astype(float)
    rgb = base * (1.0 - m[..., None]) + other * m[..., None]
    return _to_uint8(rgb), pattern


# --------------------------------------------------------------------------------------------- presets
_FLOOR_GREY = SurfaceLook(rgba=(0.35, 0.35, 0.35, 1.0), specular=0.05, shininess=0.1)


def _table_cornell_white(rng: np.random.Generator) -> tuple[SurfaceLook, SurfaceLook]:
    return SurfaceLook(rgba=(0.93, 0.93, 0.92, 1.0), specular=0.02, shininess=0.05), _FLOOR_GREY


def _table_wood(rng: np.random.Generator) -> tuple[SurfaceLook, SurfaceLook]:
    # A 0.5 m tile: 512 texels over 0.5 m is ~1 mm per texel, about a 640x480 camera's pixel at 0.7 m.
    wood = SurfaceLook(
        rgba=(1.0, 1.0, 1.0, 1.0), specular=0.15, shininess=0.3, texture=_wood_texture(), texrepeat=(2.0, 2.0)
    )
    return wood, _FLOOR_GREY


def _table_random(rng: np.random.Generator) -> tuple[SurfaceLook, SurfaceLook]:
    tex, _ = _random_pattern(rng)
    rep = float(rng.uniform(1.0, 6.0))
    table = SurfaceLook(
        rgba=(1.0, 1.0, 1.0, 1.0),
        specular=float(rng.uniform(0.0, 0.4)),
        shininess=float(rng.uniform(0.0, 0.6)),
        texture=tex,
        texrepeat=(rep, rep),
    )
    g = float(rng.uniform(0.1, 0.6))
    return table, SurfaceLook(rgba=(g, g, g, 1.0), specular=0.05, shininess=0.1)


def _unit(az: float, el: float) -> tuple[float, float, float]:
    """Direction (towards the scene) of a light at azimuth ``az``, elevation ``el`` (rad) above the table."""
    c = math.cos(el)
    return (-c * math.cos(az), -c * math.sin(az), -math.sin(el))


def _grey(x: float) -> RGB:
    return (x, x, x)


def _lighting_overhead(rng: np.random.Generator) -> LightingLook:
    # ~80 deg elevation: nearly overhead, with short shadows beside objects.
    # Light levels add up to ~0.9 on the table (0.59 sun + 0.2 ambient + 0.1 headlight): a white table
    # renders at ~210/255, bright but not clipped.
    sun = LightLook(_unit(math.radians(30.0), math.radians(80.0)), _grey(0.6), _grey(0.2), castshadow=True)
    return LightingLook((sun,), headlight_ambient=_grey(0.2), headlight_diffuse=_grey(0.1))


def _lighting_soft(rng: np.random.Generator) -> LightingLook:
    lights = tuple(
        LightLook(_unit(math.radians(az), math.radians(55.0)), _grey(0.15), _grey(0.05), castshadow=False)
        for az in (45.0, 135.0, 225.0, 315.0)
    )
    # ~0.85 on the table: 4 x 0.15 x sin(55 deg) + 0.3 ambient + 0.05 headlight.
    return LightingLook(lights, headlight_ambient=_grey(0.3), headlight_diffuse=_grey(0.05))


def _lighting_random(rng: np.random.Generator) -> LightingLook:
    n = int(rng.integers(1, 4))
    total = float(rng.uniform(0.35, 0.75))  # with the ambient and headlight: ~0.5-1.2 on the table
    lights = []
    for _ in range(n):
        az, el = rng.uniform(0.0, 2.0 * math.pi), rng.uniform(math.radians(35.0), math.radians(88.0))
        tint = rng.uniform(0.9, 1.1, 3)
        diffuse = tuple(float(x) for x in np.clip(tint * total / n, 0.0, 1.0))
        specular = _grey(float(rng.uniform(0.0, 0.3)))
        lights.append(LightLook(_unit(az, el), diffuse, specular, bool(rng.random() < 0.7)))  # type: ignore[arg-type]
    return LightingLook(
        tuple(lights),
        headlight_ambient=_grey(float(rng.uniform(0.1, 0.3))),
        headlight_diffuse=_grey(float(rng.uniform(0.0, 0.15))),
    )


#: Table preset name -> maker of (table look, floor look) from the table's random stream.
TABLE_PRESETS: dict[str, Callable[[np.random.Generator], tuple[SurfaceLook, SurfaceLook]]] = {
    "cornell_white": _table_cornell_white,
    "wood": _table_wood,
    "random": _table_random,
}

#: Lighting preset name -> maker of the lighting from the lighting's random stream.
LIGHTING_PRESETS: dict[str, Callable[[np.random.Generator], LightingLook]] = {
    "overhead": _lighting_overhead,
    "soft": _lighting_soft,
    "random": _lighting_random,
}


# ------------------------------------------------------------------------------------------- appearance
@dataclass(frozen=True)
class Appearance:
    """Table preset, lighting preset and seed (for the ``"random"`` presets). Recorded with every result.

    The defaults are the plain, matte, light table under soft light (:data:`PLAIN`; see the module docstring).
    """

    table: str = "cornell_white"
    lighting: str = "soft"  # shadowless: ~40 ms cheaper per RGB capture than "overhead" on llvmpipe
    seed: int = 0

    def __post_init__(self) -> None:
        if self.table not in TABLE_PRESETS:
            raise UnknownNameError("table preset", self.table, TABLE_PRESETS.keys())
        if self.lighting not in LIGHTING_PRESETS:
            raise UnknownNameError("lighting preset", self.lighting, LIGHTING_PRESETS.keys())
        if isinstance(self.seed, bool) or int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"Appearance seed must be a non-negative integer, got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed))

    def to_dict(self) -> dict[str, Any]:
        return {"table": self.table, "lighting": self.lighting, "seed": self.seed}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Appearance:
        unknown = set(d) - {"table", "lighting", "seed"}
        if unknown:
            raise ValueError(f"unknown Appearance keys {sorted(unknown)}; valid keys: lighting, seed, table")
        return cls(**d)

    @property
    def seeded(self) -> bool:
        """Whether the seed changes the look (a ``"random"`` table or lighting)."""
        return "random" in (self.table, self.lighting)

    def describe(self) -> str:
        """Short text for tables: ``"cornell_white/soft"``, ``"random/random/seed 3"`` (the seed only if it matters)."""
        return f"{self.table}/{self.lighting}" + (f"/seed {self.seed}" if self.seeded else "")


#: The benchmark protocols' appearance: the plain, matte, light table (``cornell_white``) under soft light.
PLAIN = Appearance(table="cornell_white", lighting="soft")
assert PLAIN == Appearance()

#: Named appearances. ``"default"`` is ``Appearance()``, the same as ``"plain"``, which every shipped protocol
#: states; ``"wood_soft"`` is the dataset generator's.
APPEARANCES: dict[str, Appearance] = {
    "plain": PLAIN,
    "default": Appearance(),
    "cornell": Appearance(table="cornell_white", lighting="overhead"),
    "wood_soft": Appearance(table="wood", lighting="soft"),
    "randomised": Appearance(table="random", lighting="random"),
}


def get_appearance(name: str, seed: int | None = None) -> Appearance:
    """A named appearance from :data:`APPEARANCES`, optionally with another seed."""
    a = lookup("appearance", APPEARANCES, name)
    return a if seed is None else Appearance(a.table, a.lighting, seed)


def table_look(appearance: Appearance) -> tuple[SurfaceLook, SurfaceLook]:
    """The (table, floor) materials of ``appearance``."""
    return TABLE_PRESETS[appearance.table](np.random.default_rng([appearance.seed, 0]))


def lighting_look(appearance: Appearance) -> LightingLook:
    """The lights of ``appearance``."""
    return LIGHTING_PRESETS[appearance.lighting](np.random.default_rng([appearance.seed, 1]))


# ------------------------------------------------------------------------------------------------ apply
_PREFIX = "appearance_"

#: Shadow-map resolution (texels) set by :func:`apply_appearance`. MuJoCo's default, 4096, made a 640x480 RGB
#: pass with one shadow-casting light ~6x slower under software (llvmpipe) rendering; 1024 looked the same at
#: table-top scale and about halved that cost.
SHADOW_MAP_SIZE = 1024


def _find_geom(spec: mujoco.MjSpec, name: str) -> Any:
    g = spec.geom(name)
    if g is None:
        raise UnknownNameError("geom", name, [x.name for x in spec.geoms if x.name])
    return g


def _world_position(element: Any) -> np.ndarray:
    """Approximate world position of a geom: its and its bodies' ``pos`` summed (body rotations ignored)."""
    p = np.array(element.pos, dtype=float)
    body = element.parent
    while body is not None and body.name != "world":
        p += np.array(body.pos, dtype=float)
        body = body.parent
    return p


def _set_material(spec: mujoco.MjSpec, geom: Any, key: str, look: SurfaceLook) -> None:
    mat_name, tex_name = f"{_PREFIX}{key}", f"{_PREFIX}{key}_tex"
    for old in (spec.material(mat_name), spec.texture(tex_name)):
        if old is not None:  # applying twice replaces the earlier appearance
            spec.delete(old)
    mat = spec.add_material(
        name=mat_name,
        rgba=list(look.rgba),
        specular=look.specular,
        shininess=look.shininess,
        reflectance=look.reflectance,
        texrepeat=list(look.texrepeat),
        texuniform=True,
    )
    if look.texture is not None:
        tex = np.ascontiguousarray(look.texture, dtype=np.uint8)
        if tex.ndim != 3 or tex.shape[2] != 3:
            raise ValueError(f"texture must be (H, W, 3) uint8, got {tex.shape}")
        t = spec.add_texture(
            name=tex_name,
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            width=tex.shape[1],
            height=tex.shape[0],
            nchannel=3,
        )
        # MjsTexture.data takes bytes (row-major RGB); add_texture(data=...) wants a list of ints, 20x slower.
        t.data = tex.tobytes()
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex_name
    geom.material = mat_name
    # A geom's own rgba overrides its material's unless it is the default, so write the same colour there.
    geom.rgba = list(look.rgba)


def apply_appearance(
    spec: mujoco.MjSpec,
    appearance: Appearance,
    table_geom: str = "table_top",
    floor_geom: str = "floor",
) -> None:
    """Write ``appearance`` into ``spec`` (before compiling).

    Gives ``table_geom`` (required) and ``floor_geom`` (if the spec has it) their materials, replaces *every*
    light in the spec by the preset's lights (so the lighting is fully set by the appearance), sets the
    headlight, and sets the shadow-map size to :data:`SHADOW_MAP_SIZE`. The directional lights are placed 3 m
    from the table along their direction (their position only matters for shadow maps). Calling it again
    replaces the previous appearance.
    """
    table = _find_geom(spec, table_geom)
    floor = spec.geom(floor_geom)
    table_mat, floor_mat = table_look(appearance)
    _set_material(spec, table, "table", table_mat)
    if floor is not None:
        _set_material(spec, floor, "floor", floor_mat)

    lighting = lighting_look(appearance)
    for light in list(spec.lights):
        spec.delete(light)
    centre = _world_position(table)
    for i, lt in enumerate(lighting.lights):
        d = np.asarray(lt.direction, float)
        d /= np.linalg.norm(d)
        spec.worldbody.add_light(
            name=f"{_PREFIX}light_{i}",
            type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
            pos=list(centre - 3.0 * d),
            dir=list(d),
            diffuse=list(lt.diffuse),
            specular=list(lt.specular),
            ambient=[0.0, 0.0, 0.0],
            castshadow=lt.castshadow,
        )
    spec.visual.quality.shadowsize = SHADOW_MAP_SIZE
    head = spec.visual.headlight
    head.active = 1
    head.ambient = list(lighting.headlight_ambient)
    head.diffuse = list(lighting.headlight_diffuse)
    head.specular = list(lighting.headlight_specular)


def export_textures(spec: mujoco.MjSpec, out_dir: str | Path, subdir: str = "textures") -> list[Path]:
    """Make ``spec`` writable with ``spec.to_xml()``: save its in-memory textures as PNG files.

    MjSpec keeps the procedural textures as data, and ``to_xml`` refuses those ("no support for buffer
    textures"). This writes each one to ``out_dir/subdir/<name>.png`` (lossless), points the texture at that
    relative path and sets ``spec.modelfiledir = out_dir`` so that ``to_xml`` (which compiles) resolves it.
    Call it on a copy (``spec.copy()``) when the original must stay in memory. Returns the files written.
    """
    out = Path(out_dir)
    written: list[Path] = []
    for tex in spec.textures:
        if tex.file or not len(tex.data):
            continue
        if tex.nchannel not in (3, 4):
            raise ValueError(f"texture {tex.name!r}: cannot write {tex.nchannel}-channel data as PNG")
        img = np.frombuffer(tex.data, dtype=np.uint8).reshape(tex.height, tex.width, tex.nchannel)
        rel = Path(subdir) / f"{tex.name}.png"
        (out / subdir).mkdir(parents=True, exist_ok=True)
        bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR if tex.nchannel == 3 else cv2.COLOR_RGBA2BGRA)
        if not cv2.imwrite(str(out / rel), bgr):
            raise OSError(f"could not write {out / rel}")
        tex.data = b""
        tex.width = tex.height = 0  # taken from the file
        tex.file = rel.as_posix()
        written.append(out / rel)
    spec.modelfiledir = str(out)
    return written
