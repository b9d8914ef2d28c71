"""Physically based rendering of a triaxial ellipsoid (plus background stars) in electrons.

Geometry.  Each sub-pixel sample at pixel (u, v) is a ray d = [x_n, y_n, 1] through the
undistorted normalised coordinates; it meets the body {(x − r)ᵀA(x − r) = 1} at the near root
of the quadratic of ``opnav.geometry.ray_ellipsoid`` (written out per component here for speed;
a test checks the two agree).  Its reduced discriminant is the limb cone
evaluated on the ray, f(d) = dᵀMd (``opnav.geometry`` eq. 1), positive inside the limb, so the
signed distance of the sample to the limb is, to first order,

    s = f / |∇_uv f|,   ∇_uv f = 2 (M d)_xy · ∂x_n/∂(u, v)     (px, positive inside)      (1)

and the part of the sample's square sub-cell (side h px) inside the limb is the exact area of a
square cut by a straight line at distance s with normal n = ∇f/|∇f| (p = |n_x| h/2 ≥ q = |n_y| h/2):

    c(s) = 1 − (p + q − s)² / (8pq)   for p − q < s < p + q,
    c(s) = ½ + s / (2p)                for |s| ≤ p − q,        c(−s) = 1 − c(s).           (2)

Eq. (2) is exact for a straight limb; the limb's curvature across a sub-cell adds at most its
sagitta h²/(8ρ) for a limb of curvature radius ρ px (5e-5 px at h = 1/8, ρ = 40 px), so the
rendered coverage is exact at the 1e-4 level rather than quantised to 1/n² as point sampling
would be.  A cell the limb cuts is shaded not at its centre but at the depth where √depth equals
its mean over the covered part (eq. 4, ``_cut_cell_depth``), because cos(emission) grows as
√depth there; a shading ray that still misses is taken at its closest approach, projected
radially onto the surface.

Sampling.  Only the limb ellipse's bounding box (``limb_truth(...).ellipse``, through the lens
distortion when there is any, plus a margin) is traced.  A first pass evaluates eq. (1) at pixel
centres; pixels within ``limb_band_px`` of the limb get ``limb_supersample``² samples, interior
pixels ``supersample``² = n² samples (the shading is smooth there) except those within
``near_limb_band_px``, where cos(emission) ∝ √(distance to the limb) varies fastest; outside pixels
get none.  The midpoint rule M of a pixel (the mean of its n² sub-cell values, times the pixel)
misses the pixel integral I by its leading error term, which the 5-point Laplacian of M over the
pixel and its four neighbours (Δ₅M = M_left + M_right + M_up + M_down − 4 M) supplies:

    I = M + Δ₅M / (24 n²) + O(n⁻⁴ ∂⁴I)                                                     (5)

Interior pixels use eq. (5) with n = ``supersample``: one sample per pixel (the default) is
second-order accurate, 2e-6 of the peak against an 8×8 reference on a smooth disk, 100× better
than the plain centre sample.  Across the albedo texture's lattice planes (trilinear, C⁰) the rule
is first order: on the bench's textured 1024² disk its largest interior error is 8e-4 of the peak
against 3e-4 for the 2×2 midpoint rule used before (p99 1.6e-4 against 7.5e-5; 0.1 of the shot
noise in the worst pixel).  Near-limb pixels use eq. (5) with n = max(supersample, 2,
limb_supersample // 4) where they lie ≥ 1 + 1/√2 px (plus the band margin) inside the limb, so
their neighbours are whole, and the plain midpoint rule with max(supersample, limb_supersample // 2)
per side next to the limb band; against the 8×8 / 32×32 reference that is as accurate as the
4×4 midpoint rule used before there (same largest error; untextured, half the mean error or less;
textured, p99 and mean within 8 %) at a quarter of the samples.  Interior
pixels whose centre is unlit by more than the largest turn of the surface normal across the
pixel are skipped (most of a crescent's box); pixels the terminator may cross get
``limb_supersample``² samples, because the kink of max(mu0, 0) biases the midpoint rule by
−h²/24 per unit slope jump, the same sign all along the terminator.

Texture.  The albedo is modulated by a smooth random field stored on a body-fixed cubic lattice
(Gaussian-filtered white noise, seeded) and looked up trilinearly at each sample's surface
point, so the texture turns with the body and is the same in every frame.

Radiometry.  With the solar irradiance E = 1361 W m⁻² · (1 AU / d_sun)², a sample's radiance is
(I/F)·E/π (``opnav.photometry``), and its electrons

    N_e = (I/F) · E/π · A_ap · τ · QE · t_exp · Ω / (h c / λ),   Ω = h_px² cos³θ / (f_x f_y) (3)

with Ω the pinhole solid angle of the sub-cell at field angle θ (times the Jacobian of the
undistortion), A_ap = π D²/4, τ the optics transmission and λ ≈ 600 nm.  The aperture's
obliquity (the fourth cosine of natural vignetting) is not modelled, so a body's total signal
is its irradiance at the aperture times A_ap, as for stars.

PSF.  The body is rendered onto its box grown by ⌈4σ⌉ + 1 px on every side (the box may reach that far
past the image), blurred (zero padding) and cropped to the image, so the result does not depend on the
bounding box or on the image border cutting the body.  The blur is the exact pixel response of the Gaussian
to radiance constant over cells (``opnav.sim.psf`` eq. 6): the limb-band pixels blurred sub-cell by sub-cell
(their ``limb_supersample``² cells, exact coverage), every other pixel as one cell, linear with its neighbours'
limited slope (eq. 6′).  Until session 11 the pixel values were blurred with the sampled Gaussian, which errs
across the limb's step by up to 9 % of it at σ = 0.5 px and 1.6 % at 1 px.  Stars are added after the blur as
pixel-integrated Gaussians of the same σ (``opnav.sim.starfield`` eq. 3).

References
----------
Christian, J. A. & Robinson, S. B. (2016), Noniterative horizon-based optical navigation by
Cholesky factorization, JGCD 39(12) (limb cone behind eq. 1).
McEwen, A. S. (1991), Icarus 92, 298–311 (reflectance models, ``opnav.photometry``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import gaussian_filter

from opnav.bodies import Body
from opnav.camera import Camera
from opnav.frame import StarTruth
from opnav.geometry import conic_to_ellipse, limb_cone, limb_conic, ray_ellipsoid
from opnav.photometry import DEFAULTS, H_APPROXIMATIONS, LAW_PARAMETERS, LAWS, ReflectanceLaw, check_parameter
from opnav.sim.psf import blur
from opnav.sim.sensor import SensorConfig, apply_sensor
from opnav.sim.starfield import draw_stars, star_photon_flux

F64 = NDArray[np.float64]

SOLAR_IRRADIANCE_1AU_W_M2 = 1361.0
AU_M = 1.495978707e11
PLANCK_J_S = 6.62607015e-34
LIGHT_SPEED_M_S = 299792458.0
PSF_TRUNCATE_SIGMAS = 4.0
SAMPLES_PER_CHUNK = 1 << 15
"""Rays traced per vectorised batch: each (N,) temporary is 256 KB, so a batch's working set stays in the
L2 cache (1.3× faster than 2¹⁸ at 1024², the same output) while numpy calls stay large."""
SUNLIT_GATHER_FRACTION = 0.75
"""``_trace`` shades only the sunlit samples (mu0 > 0; the others weigh exactly 0) of a batch at most this
fraction of which is sunlit, and every sample of the others (gathering costs more than it saves there)."""
TEXTURE_EXTENT = 1.05
"""Half-width of the texture lattice in largest body radii (covers the whole surface)."""
TEXTURE_MAX_CELLS = 200
"""Lattice cells per side at most (8e6 cells, 64 MB), reached for texture_scale ≲ 0.026."""
BLOCK_PX = 8
"""Side of the pixel blocks classified first (deep inside / outside / night decided per block)."""
BAND_SAMPLES_PER_BLOCK = 1 << 18
"""Limb-band sub-cells classified at once (``_accumulate``): their whole and cut subsets are then traced
in full-sized batches rather than in fragments of each ``SAMPLES_PER_CHUNK`` batch."""
BAND_MARGIN_PX = 0.02
"""Least margin of the limb band's sub-cell classification (``_accumulate``), px; the limb's curvature adds to it."""
SMALL_BODY_AXIS_PX = 4.0
"""Below this limb semi-minor axis every box pixel is sampled finely (eq. 1 is first order)."""


@dataclass(frozen=True)
class SurfaceConfig:
    """Reflectance and albedo of the body's surface.

    Attributes
    ----------
    reflectance : str
        Reflectance law, one of ``opnav.photometry.LAWS``: "lambert", "lommel_seeliger",
        "lunar_lambert", "minnaert" or "hapke".  :attr:`law` gives it as a ``ReflectanceLaw``.
    albedo : float
        Mean albedo, the I/F at normal incidence and emission (≥ 0); ~0.12 Moon, ~0.17 Mars.
        Every law is normalised to it (for "hapke", ``opnav.photometry.hapke_normal_albedo``
        of its parameters gives Hapke's physical value).
    lunar_lambert_L : float or None
        Fixed limb parameter L in [0, 1] of the lunar-Lambert model; None uses McEwen's L(α).
    texture_amplitude : float
        Relative standard deviation of the albedo texture (≥ 0; 0 = uniform albedo).  The albedo
        is albedo·max(0, 1 + amplitude·n(x)) with n a unit-variance smooth field on the body.
    texture_seed : int
        Seed of the texture field; the same seed gives the same surface.
    texture_scale : float
        Correlation length of the texture's fine component as a fraction of the body's mean radius
        (≥ 0.01); a second component 2.5× coarser is mixed in equal parts.
    minnaert_k : float
        Minnaert exponent k in [0, 1] (1 = Lambert, ½ = flat disk at zero phase).
    single_scattering_albedo, asymmetry, opposition_amplitude, opposition_width : float
        Hapke's w in (0, 1], Henyey–Greenstein ξ in (−1, 1) (< 0 backscattering), surge amplitude
        B0 ≥ 0 and width h > 0; see ``opnav.photometry.ReflectanceLaw``.
    h_function : str
        The H function Hapke's law is rendered with: ``"2002"`` (eq. 7′ of ``opnav.photometry``, the default) or
        ``"1981"`` (eq. 7).

    The law parameters are read only by their own law (``opnav.photometry.LAW_PARAMETERS``);
    the others are validated but ignored, and :attr:`law` leaves them at their defaults.
    """

    reflectance: str = "lunar_lambert"
    albedo: float = 0.12
    lunar_lambert_L: float | None = None
    texture_amplitude: float = 0.0
    texture_seed: int = 0
    texture_scale: float = 0.05
    minnaert_k: float = DEFAULTS["minnaert_k"]
    single_scattering_albedo: float = DEFAULTS["single_scattering_albedo"]
    asymmetry: float = DEFAULTS["asymmetry"]
    opposition_amplitude: float = DEFAULTS["opposition_amplitude"]
    opposition_width: float = DEFAULTS["opposition_width"]
    h_function: str = H_APPROXIMATIONS[0]

    def __post_init__(self) -> None:
        if self.reflectance not in LAWS:
            raise ValueError(f"reflectance must be one of {sorted(LAWS)}, got {self.reflectance!r}")
        if self.h_function not in H_APPROXIMATIONS:
            raise ValueError(f"SurfaceConfig.h_function must be one of {', '.join(map(repr, H_APPROXIMATIONS))}, "
                             f"got {self.h_function!r}")
        if not (np.isfinite(self.albedo) and self.albedo >= 0):
            raise ValueError(f"SurfaceConfig.albedo must be >= 0, got {self.albedo!r}")
        for name in DEFAULTS:
            check_parameter("SurfaceConfig", name, getattr(self, name))
        if not (np.isfinite(self.texture_amplitude) and self.texture_amplitude >= 0):
            raise ValueError(f"SurfaceConfig.texture_amplitude must be >= 0, got {self.texture_amplitude!r}")
        if not (np.isfinite(self.texture_scale) and self.texture_scale >= 0.01):
            raise ValueError(f"SurfaceConfig.texture_scale must be >= 0.01, got {self.texture_scale!r}")

    @property
    def law(self) -> ReflectanceLaw:
        """The reflectance law with its own parameters (the other laws' parameters at their defaults) as it is rendered:
        Hapke's with its H function stated (:attr:`h_function`)."""
        form = {"h_function": self.h_function} if self.reflectance == "hapke" else {}
        return ReflectanceLaw(self.reflectance, **{p: getattr(self, p) for p in LAW_PARAMETERS[self.reflectance]}, **form)

    def with_law(self, law: ReflectanceLaw) -> SurfaceConfig:
        """This surface (albedo, texture) with ``law`` and its parameters instead of the current law (a Hapke law
        that leaves its H function open is rendered with the default one)."""
        if not isinstance(law, ReflectanceLaw):
            raise ValueError(f"law must be an opnav.photometry.ReflectanceLaw, got {type(law).__name__}")
        return replace(self, reflectance=law.name, **law.parameters(), h_function=law.h_function or H_APPROXIMATIONS[0])


@dataclass(frozen=True)
class OpticsConfig:
    """Telescope, PSF and sampling.

    Attributes
    ----------
    aperture_diameter_m : float
        Entrance-pupil diameter, m (> 0); signal scales with its square.
    transmission : float
        Optics throughput in (0, 1].
    psf_sigma_px : float
        Gaussian PSF standard deviation, px (≥ 0; 0 = no blur).  Real cameras: 0.5–1.5.
    star_sigma_px : float or None
        PSF σ used for stars; None = ``psf_sigma_px``.  Must be > 0 when stars are drawn
        (centroids are unbiased to 1e-4 px for σ ≥ 0.6).
    supersample : int
        Samples per pixel side for pixels well inside the limb (≥ 1); the shading there is smooth and
        the midpoint rule's leading error is removed (eq. 5), so 1 is second-order accurate.
    limb_supersample : int
        Samples per pixel side for pixels within ``limb_band_px`` of the limb (≥ 1).
    limb_band_px : float
        Half-width of the finely sampled band around the limb, px (≥ 0.75 so it covers every
        pixel the limb crosses).
    near_limb_band_px : float
        Interior pixels closer than this to the limb (and beyond ``limb_band_px``), where the
        emission angle changes fastest, get max(supersample, 2, limb_supersample // 4) samples per
        side and eq. (5), or max(supersample, limb_supersample // 2) next to the limb band.
    wavelength_m : float
        Mean wavelength for the photon energy h c / λ, m.
    """

    aperture_diameter_m: float = 0.01
    transmission: float = 0.8
    psf_sigma_px: float = 0.8
    star_sigma_px: float | None = None
    supersample: int = 1
    limb_supersample: int = 8
    limb_band_px: float = 1.5
    near_limb_band_px: float = 6.0
    wavelength_m: float = 600e-9

    def __post_init__(self) -> None:
        def need(name: str, ok: bool, what: str) -> None:
            if not ok:
                raise ValueError(f"OpticsConfig.{name} must be {what}, got {getattr(self, name)!r}")

        need("aperture_diameter_m", np.isfinite(self.aperture_diameter_m) and self.aperture_diameter_m > 0, "> 0")
        need("transmission", np.isfinite(self.transmission) and 0 < self.transmission <= 1, "in (0, 1]")
        need("psf_sigma_px", np.isfinite(self.psf_sigma_px) and self.psf_sigma_px >= 0, ">= 0")
        need("star_sigma_px", self.star_sigma_px is None or (np.isfinite(self.star_sigma_px) and self.star_sigma_px > 0),
             "> 0 or None")
        need("supersample", int(self.supersample) == self.supersample and 1 <= self.supersample <= 16,
             "an integer in [1, 16]")
        need("limb_supersample", int(self.limb_supersample) == self.limb_supersample and 1 <= self.limb_supersample <= 64,
             "an integer in [1, 64]")
        need("limb_band_px", np.isfinite(self.limb_band_px) and self.limb_band_px >= 0.75, ">= 0.75")
        need("near_limb_band_px", np.isfinite(self.near_limb_band_px) and self.near_limb_band_px >= self.limb_band_px,
             ">= limb_band_px")
        need("wavelength_m", np.isfinite(self.wavelength_m) and self.wavelength_m > 0, "> 0")

    @property
    def aperture_area_m2(self) -> float:
        return float(np.pi * 0.25 * self.aperture_diameter_m**2)

    @property
    def effective_star_sigma_px(self) -> float:
        return self.psf_sigma_px if self.star_sigma_px is None else float(self.star_sigma_px)


@dataclass(frozen=True)
class Rendered:
    """One rendered exposure.

    ``image``: (H, W) uint16 digital numbers after the sensor model.  ``signal_e``: (H, W)
    noise-free expected electrons (after the PSF, before noise; QE applied), for Cramér–Rao
    bounds.  ``stars``: the stars actually drawn (in front of the camera, centre inside the
    image, not occulted by the body), or None when no stars were given.
    """

    image: NDArray[np.uint16]
    signal_e: F64
    stars: StarTruth | None


@dataclass(frozen=True)
class _Scene:
    """Per-frame constants shared by every traced batch (camera frame)."""

    A: F64
    r: F64
    Ar: F64
    c: float
    M: F64
    sun: F64
    R_cam_from_body: F64
    surface: SurfaceConfig
    e_per_if_sr: float  # eq. (3) without I/F and Ω: electrons per unit I/F per steradian
    texture: F64 | None  # unit-variance field on a body-fixed lattice spanning ±TEXTURE_EXTENT max radii
    max_radius_m: float
    min_curvature_radius_m: float


def _check_vector(name: str, v: ArrayLike, shape: tuple[int, ...]) -> F64:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite array of shape {shape}, got shape {a.shape}")
    return a


def _dot(coeffs, arrays, const: float | None = None, *, out: F64 | None = None, tmp: F64 | None = None) -> F64:
    """c₀a₀ + c₁a₁ + … (+ const), summed left to right as the written expression (the same bits), into
    ``out`` (new when None) through one scratch array ``tmp``: the per-sample expressions below use it and
    in-place updates rather than a new temporary per operation, 1.1–1.3× faster at ``SAMPLES_PER_CHUNK``."""
    out = np.multiply(arrays[0], coeffs[0], out=out)
    tmp = np.empty_like(out) if tmp is None else tmp
    for c, a in zip(coeffs[1:], arrays[1:]):
        out += np.multiply(a, c, out=tmp)
    if const is not None:
        out += const
    return out


@lru_cache(maxsize=8)
def _texture_lattice(seed: int, sigma: float) -> F64:
    """Smooth unit-variance random field on a cubic lattice over [−E, E]³ (E = ``TEXTURE_EXTENT``, in
    units of the body's largest radius): white noise smoothed by Gaussians of σ and 2.5σ, each
    scaled to unit variance, summed and rescaled.  A pure function of (seed, σ), memoised because
    consecutive frames of a scenario share it; the returned array is read-only."""
    n = int(np.clip(np.ceil(2.0 * TEXTURE_EXTENT / (0.4 * sigma)), 16, TEXTURE_MAX_CELLS))  # ≥ 2.5 cells per σ
    cell = 2.0 * TEXTURE_EXTENT / (n - 1)
    noise = np.random.default_rng(seed).standard_normal((n, n, n))
    parts = []
    for s in (sigma, 2.5 * sigma):
        g = gaussian_filter(noise, s / cell, mode="wrap")
        parts.append(g / g.std())
    field = (parts[0] + parts[1]) / np.std(parts[0] + parts[1])
    field.setflags(write=False)
    return field


def _albedo(scene: _Scene, rx: F64, ry: F64, rz: F64) -> F64:
    """Textured albedo at surface points given relative to the body centre in the camera frame (N,)
    each: trilinear lookup of the body-fixed lattice, so the texture turns with the body.

    Written out as eight gathers (from views of the flat lattice shifted by each corner's offset) and
    seven lerps, equal to ``scipy.ndimage.map_coordinates(order=1)`` to rounding.  Surface points lie
    within the largest radius and the lattice spans ``TEXTURE_EXTENT`` > 1 of it, so no index is clamped."""
    s, lat = scene.surface, scene.texture
    n = lat.shape[0]
    to_index = scene.R_cam_from_body * ((n - 1) / (2.0 * TEXTURE_EXTENT * scene.max_radius_m))  # v_body = Rᵀ v_cam
    half = 0.5 * (n - 1)
    tmp = np.empty(rx.shape)
    base = None
    frac = []
    for j, stride in enumerate((n * n, n, 1)):
        c = _dot(to_index[:, j], (rx, ry, rz), half, tmp=tmp)  # lattice index, ≥ 0
        k = c.astype(np.intp)
        c -= k
        frac.append(c)
        if stride != 1:
            k *= stride
        base = k if base is None else np.add(base, k, out=base)
    tx, ty, tz = frac
    flat = lat.reshape(-1)

    def lerp_z(offset: int) -> F64:  # lo + tz (hi − lo), in place
        lo = flat[offset:].take(base, mode="clip")  # no index is clamped (above); "clip" skips the bounds check
        hi = flat[offset + 1:].take(base, out=tmp, mode="clip")
        hi -= lo
        hi *= tz
        lo += hi
        return lo

    c00, c01, c10, c11 = lerp_z(0), lerp_z(n), lerp_z(n * n), lerp_z(n * n + n)
    c01 -= c00  # c0 = c00 + ty (c01 − c00)
    c01 *= ty
    c0 = np.add(c00, c01, out=c00)
    c11 -= c10  # field = c0 + tx (c10 + ty (c11 − c10) − c0)
    c11 *= ty
    c11 += c10
    c11 -= c0
    c11 *= tx
    field = np.add(c0, c11, out=c0)
    field *= s.texture_amplitude  # albedo · max(0, 1 + amplitude · field)
    field += 1.0
    np.maximum(field, 0.0, out=field)
    field *= s.albedo
    return field


def _square_coverage(s: F64, nx: F64, ny: F64, h: float) -> F64:
    """Fraction of a square of side h on the inner side of a line at signed distance s, eq. (2)."""
    a = 0.5 * h * np.abs(nx)
    b = 0.5 * h * np.abs(ny)
    p, q = np.maximum(a, b), np.minimum(a, b)
    x = np.abs(s)
    with np.errstate(divide="ignore", invalid="ignore"):
        corner = 1.0 - np.square(np.maximum(p + q - x, 0.0)) / (8.0 * p * q)
        linear = 0.5 + x / (2.0 * p)
    inner = np.where(x <= p - q, linear, np.where(x < p + q, corner, 1.0))
    return np.where(s >= 0, inner, 1.0 - inner)


def _rays(camera: Camera, u: F64, v: F64) -> tuple[F64, F64, F64, F64, F64, F64, F64]:
    """Undistorted normalised coordinates (x_n, y_n) of pixels (u, v), the chain-rule factors
    ∂x_n/∂u, ∂y_n/∂u, ∂x_n/∂v, ∂y_n/∂v, and |det ∂x_n/∂x_d| for the solid angle (all (N,); without
    distortion the four derivatives and the determinant are the scalars 1/f_x, 0, 0, 1/f_y and 1)."""
    xd = np.subtract(u, camera.cx)
    xd /= camera.fx
    yd = np.subtract(v, camera.cy)
    yd /= camera.fy
    if not camera.has_distortion:
        return xd, yd, 1.0 / camera.fx, 0.0, 0.0, 1.0 / camera.fy, 1.0
    xn = camera.undistort(np.stack([xd, yd], axis=-1))
    eps = 1e-7  # central differences of the forward distortion: truncation error ~ eps²
    jx = (camera.distort(xn + [eps, 0.0]) - camera.distort(xn - [eps, 0.0])) / (2 * eps)  # ∂x_d/∂x_n
    jy = (camera.distort(xn + [0.0, eps]) - camera.distort(xn - [0.0, eps])) / (2 * eps)  # ∂x_d/∂y_n
    det = jx[:, 0] * jy[:, 1] - jy[:, 0] * jx[:, 1]
    # inverse Jacobian ∂x_n/∂x_d, then ∂x_d/∂u = 1/fx, ∂y_d/∂v = 1/fy
    xu, yu = jy[:, 1] / det / camera.fx, -jx[:, 1] / det / camera.fx
    xv, yv = -jy[:, 0] / det / camera.fy, jx[:, 0] / det / camera.fy
    return xn[:, 0], xn[:, 1], xu, yu, xv, yv, 1.0 / np.abs(det)


def _limb_distance(camera: Camera, scene: _Scene, u: F64, v: F64, *, with_distance: bool = True):
    """Rays d = (x, y, 1), the discriminant f = dᵀMd (the limb cone, ``geometry`` eq. 1; equal to
    ``geometry.ray_ellipsoid``'s for the ray d), b = dᵀAr, and (``with_distance``) the signed
    distance s of eq. (1), px, and the unit limb normal (n_u, n_v) in pixels, for pixels (u, v) (N,).

    Written out per component (d_z = 1) rather than with (N, 3) products: 3–4× faster."""
    x, y, xu, yu, xv, yv, det = _rays(camera, u, v)
    M, Ar = scene.M, scene.Ar
    tmp = np.empty(x.shape)
    gx = _dot((M[0, 0], M[0, 1]), (x, y), M[0, 2], tmp=tmp)  # ½ ∂f/∂x_n
    gy = _dot((M[0, 1], M[1, 1]), (x, y), M[1, 2], tmp=tmp)
    rest = _dot((M[0, 2], M[1, 2]), (x, y), M[2, 2], tmp=tmp)
    f = _dot((gx, gy), (x, y), tmp=tmp)
    f += rest  # dᵀMd = x gx + y gy + (M₀₂ x + M₁₂ y + M₂₂)
    b = _dot((Ar[0], Ar[1]), (x, y), Ar[2], out=rest, tmp=tmp)
    if not with_distance:
        return x, y, det, f, b, None, None, None
    if camera.has_distortion:
        gu = 2.0 * (gx * xu + gy * yu)
        gv = 2.0 * (gx * xv + gy * yv)
    else:  # the same numbers: adding gy · 0 leaves every bit
        gu = 2.0 * (gx * xu)
        gv = 2.0 * (gy * yv)
    norm = np.hypot(gu, gv)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(norm > 0, f / norm, np.inf * np.sign(f))  # eq. (1)
        nu, nv = gu / norm, gv / norm
    s = np.where(b > 0, s, -np.inf)  # only the tangent cone's forward nappe is the body
    return x, y, det, f, b, s, nu, nv


def _cut_cell_depth(s: F64, nu: F64, nv: F64, h: float) -> F64:
    """Depth δ* inside the limb (px) at which to shade a sub-cell the limb cuts (eq. 4).

    Near the limb cos(emission) grows as √δ with the depth δ, so the cell's mean radiance is
    taken at the δ* with √δ* = mean of √δ over the covered part of the cell:

        √δ* = ∫ √δ ρ(δ) dδ / ∫ ρ(δ) dδ   over δ ≥ 0,                                       (4)

    ρ the trapezoidal density of the square's area along the normal: rising over [s − p − q,
    s − p + q], flat to s + p − q, falling to s + p + q (q = 0: a rectangle).  On each piece ρ is
    linear in δ, so both integrals are closed-form sums of δ^{3/2} and δ^{5/2} terms — exact, where
    the 16-point Gauss–Legendre rule used before erred by up to 0.6 % in δ* at the ramps' kinks.
    Shading at the cell centre (or at the limb point when the centre is outside) instead biases
    limb pixels of Lommel–Seeliger-like models by up to a few per cent at limb_supersample = 4."""
    a, b = 0.5 * h * np.abs(nu), 0.5 * h * np.abs(nv)
    p, q = np.maximum(a, b), np.minimum(a, b)
    lo, hi = s - (p + q), s + (p + q)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(q > 0, 0.5 / q, 0.0)  # ρ's slope on the ramps (ρ = 1 on the flat part)
    num = np.zeros(s.shape)
    den = np.zeros(s.shape)
    for start, end, alpha, beta in ((lo, s - (p - q), -lo * slope, slope), (s - (p - q), s + (p - q), 1.0, 0.0),
                                    (s + (p - q), hi, hi * slope, -slope)):  # ρ = α + β δ on [start, end]
        A, B = np.maximum(start, 0.0), np.maximum(end, 0.0)
        A3, B3 = A * np.sqrt(A), B * np.sqrt(B)
        den += alpha * (B - A) + beta * 0.5 * (B * B - A * A)
        num += alpha * (2.0 / 3.0) * (B3 - A3) + beta * 0.4 * (B * B3 - A * A3)
    return np.square(num / den)


def _trace(camera: Camera, scene: _Scene, u: F64, v: F64, h: float, *, coverage_only: bool,
           interior: bool = False) -> F64:
    """Per-sample weights (N,) for sub-cells of side h px centred at (u, v): covered area in px²
    (``coverage_only``) or electrons, eqs. (1)–(3).  ``interior`` samples lie in pixels at least
    ``limb_band_px`` inside the limb, so their cells are whole and eq. (2) is skipped."""
    x, y, det, f, b, s, nu, nv = _limb_distance(camera, scene, u, v, with_distance=not interior)
    if interior:
        inside = (f >= 0) & (b > 0)
        cov = None if inside.all() else inside.astype(np.float64)  # None: every cell whole (most batches)
    else:
        cov = (s > 0).astype(np.float64)
        part = np.flatnonzero(np.abs(s) < h)  # only these cells can be partly covered (|s| < h/√2)
        cov[part] = _square_coverage(s[part], nu[part], nv[part], h)  # eq. (2)
        if not coverage_only:
            cut = part[(cov[part] > 0) & (cov[part] < 1)]
            step = _cut_cell_depth(s[cut], nu[cut], nv[cut], h) - s[cut]  # px along the inward normal
            x[cut], y[cut], _, f[cut], b[cut], _, _, _ = _limb_distance(
                camera, scene, u[cut] + step * nu[cut], v[cut] + step * nv[cut], with_distance=False)
    if coverage_only:
        return np.full(u.shape, h * h) if cov is None else cov * (h * h)
    out = lit = None
    if cov is not None:
        lit = np.flatnonzero(cov > 0)
        if lit.size == 0:
            return np.zeros(u.shape)
        if lit.size < u.size:  # gather the covered samples
            x, y, f, b, cov = x[lit], y[lit], f[lit], b[lit], cov[lit]
            det = det[lit] if np.ndim(det) else det
            out = np.zeros(u.shape)
    rx, ry, rz, mu0, mu, dn, _ = _surface(scene, x, y, f, b, all_hit=True if cov is None else None)
    day = mu0 > 0.0  # every law is exactly 0 where mu0 <= 0: shade only the sunlit samples when a quarter is dark
    if np.count_nonzero(day) <= SUNLIT_GATHER_FRACTION * day.size:
        keep = np.flatnonzero(day)
        if keep.size == 0:
            return np.zeros(u.shape)
        x, y, rx, ry, rz, mu0, mu, dn = (a[keep] for a in (x, y, rx, ry, rz, mu0, mu, dn))
        det = det[keep] if np.ndim(det) else det
        cov = None if cov is None else cov[keep]
        lit = keep if lit is None else lit[keep]
        if out is None:
            out = np.zeros(u.shape)
    sun = scene.sun
    phase = _dot((sun[0], sun[1]), (x, y), sun[2])  # arccos(clip(−d·sun / |d|, −1, 1)), in place
    np.negative(phase, out=phase)
    phase /= dn
    np.clip(phase, -1.0, 1.0, out=phase)
    np.arccos(phase, out=phase)
    albedo = scene.surface.albedo if scene.texture is None else _albedo(scene, rx, ry, rz)
    i_over_f = scene.surface.law.radiance_factor(mu0, mu, phase, albedo)
    w = np.multiply(dn, dn)  # eq. (3): Ω = h² det / (|d|³ f_x f_y) (cos³θ = 1/|d|³), then w = I/F · e · Ω (· cov)
    w *= dn
    w *= camera.fx
    w *= camera.fy
    np.divide((h * h) * det, w, out=w)
    w *= scene.e_per_if_sr
    if cov is not None:
        w *= cov
    w *= i_over_f
    if out is None:
        return w
    out[lit] = w
    return out


def _surface(scene: _Scene, x: F64, y: F64, f: F64, b: F64, *, all_hit: bool | None = None):
    """Surface point (relative to the body centre, camera frame), cos incidence mu0, cos emission mu
    (≥ 1e-12), |d| and the range parameter t for rays d = (x, y, 1) with discriminant f and b = dᵀAr.
    Rays that just miss are taken at their closest approach, projected radially onto the surface.
    ``all_hit``: every f ≥ 0, known to the caller (None: tested here)."""
    a = np.multiply(b, b)  # dᵀAd = (b² − f) / c, from f = b² − a·c
    a -= f
    a /= scene.c
    if all_hit is None:
        hit = f >= 0
        all_hit = bool(np.all(hit))
    if all_hit:  # interior batches: the near root only
        root = np.sqrt(f)
        t = np.subtract(b, root)
        t /= a
    else:
        t = np.where(hit, (b - np.sqrt(np.maximum(f, 0.0))) / a, b / a)  # near root, or closest approach
    r, A = scene.r, scene.A
    rx = np.multiply(t, x)
    rx -= r[0]
    ry = np.multiply(t, y)
    ry -= r[1]
    rz = np.subtract(t, r[2])
    if not all_hit:
        k = np.where(hit, 1.0, 1.0 / np.sqrt(
            A[0, 0] * rx * rx + A[1, 1] * ry * ry + A[2, 2] * rz * rz
            + 2.0 * (A[0, 1] * rx * ry + A[0, 2] * rx * rz + A[1, 2] * ry * rz)))
        rx *= k
        ry *= k
        rz *= k
    tmp = a  # scratch from here on
    q = (rx, ry, rz)
    nx = _dot((A[0, 0], A[0, 1], A[0, 2]), q, tmp=tmp)  # outward normal ∝ A (q − r)
    ny = _dot((A[0, 1], A[1, 1], A[1, 2]), q, tmp=tmp)
    nz = _dot((A[0, 2], A[1, 2], A[2, 2]), q, tmp=tmp)
    normal = (nx, ny, nz)
    inv_n = _dot(normal, normal, tmp=tmp)  # 1 / |n|
    np.sqrt(inv_n, out=inv_n)
    np.divide(1.0, inv_n, out=inv_n)
    dn = _dot((x, y), (x, y), 1.0, tmp=tmp)  # |d| = √(x² + y² + 1)
    np.sqrt(dn, out=dn)
    sun = scene.sun
    mu0 = _dot((sun[0], sun[1], sun[2]), normal, tmp=tmp)
    mu0 *= inv_n
    if all_hit:  # −n·d = b − t·dᵀAd = √f at the near root: no cancellation as mu → 0⁺ at the limb
        mu = root
    else:
        mu = _dot((nx, ny), (x, y), nz, tmp=tmp)
        np.negative(mu, out=mu)
    mu *= inv_n  # mu = max(cos_e / (|n| |d|), 1e-12)
    mu /= dn
    np.maximum(mu, 1e-12, out=mu)
    return rx, ry, rz, mu0, mu, dn, t


def _lighting_class(camera: Camera, scene: _Scene, cols: NDArray, rows: NDArray, *,
                    scale: float = 1.0) -> tuple[NDArray, NDArray]:
    """Interior pixels certainly unlit everywhere (night) and pixels the terminator may cross.

    The surface normal turns by at most Δθ = ½√2 · (range / f) / (mu · ρ_min) within a pixel
    (ρ_min = c²/a, the smallest radius of curvature of the ellipsoid), so mu0 stays within
    1.5 Δθ (a safety factor) of its value at the centre; ``scale`` px wide cells turn ``scale`` times more."""
    u, v = cols.astype(np.float64), rows.astype(np.float64)
    x, y, det, f, b, _, _, _ = _limb_distance(camera, scene, u, v, with_distance=False)
    _, _, _, mu0, mu, dn, t = _surface(scene, x, y, f, b)
    footprint = t * dn * np.sqrt(det) / min(camera.fx, camera.fy)  # m per px at the surface
    turn = 1.5 * 0.5 * np.sqrt(2.0) * scale * footprint / (mu * scene.min_curvature_radius_m)
    return mu0 + turn < 0.0, np.abs(mu0) <= turn


def _subsample_offsets(n: int) -> F64:
    """Centres (n², 2) of an n×n grid of sub-cells in a unit pixel, relative to its centre."""
    g = (np.arange(n) + 0.5) / n - 0.5
    uu, vv = np.meshgrid(g, g)
    return np.stack([uu.ravel(), vv.ravel()], axis=-1)


def _accumulate(camera: Camera, scene: _Scene, cols: NDArray, rows: NDArray, n: int, *, coverage_only: bool,
                interior: bool = False, margin: float | None = None, per_cell: bool = False) -> F64:
    """Sum of the n×n sub-cell weights of each listed pixel (M,), in batches; with ``per_cell`` the weights
    themselves (M, n, n), [v, u] order (the PSF blurs a limb pixel cell by cell, eq. 6).

    With ``margin`` (px; limb pixels only), each sub-cell's eq. (1) distance is first predicted from its
    pixel's, s_c + n·δ (δ its offset): cells predicted beyond ``margin`` + h/√2 outside the limb weigh
    nothing and are not traced, those as far inside are whole (eq. 2 skipped), the rest are traced in
    full; each kind in batches of ``SAMPLES_PER_CHUNK`` gathered from blocks of ``BAND_SAMPLES_PER_BLOCK``.
    A pixel whose every cell is predicted outside (s_c below −(reach + sure), reach the farthest cell
    centre's offset) or whole is decided without predicting its cells (the same classes, so the same output).
    ``margin`` must bound the prediction's error (the limb's curvature across the pixel)."""
    offs = _subsample_offsets(n)
    out = np.empty((cols.size, n * n))
    h = 1.0 / n
    per = max(1, (SAMPLES_PER_CHUNK if margin is None else BAND_SAMPLES_PER_BLOCK) // (n * n))
    for i in range(0, cols.size, per):
        c, r = cols[i:i + per], rows[i:i + per]
        if margin is None:
            if n == 1:  # the pixel centres themselves
                out[i:i + per, 0] = _trace(camera, scene, c.astype(np.float64), r.astype(np.float64), h,
                                           coverage_only=coverage_only, interior=interior)
                continue
            u = (c[:, None] + offs[None, :, 0]).ravel()
            v = (r[:, None] + offs[None, :, 1]).ravel()
            out[i:i + per] = _trace(camera, scene, u, v, h, coverage_only=coverage_only, interior=interior).reshape(-1, n * n)
            continue
        _, _, _, _, _, s, nu, nv = _limb_distance(camera, scene, c.astype(np.float64), r.astype(np.float64))
        sure = margin + h / np.sqrt(2.0)
        reach = (0.5 - 0.5 * h) * np.sqrt(2.0) + 1e-9  # farthest sub-cell centre from the pixel's (+ rounding)
        with np.errstate(invalid="ignore"):
            keep = np.flatnonzero(~(s + reach < -sure))  # pixels with a cell not predicted outside (NaN: kept)
            all_whole = (s[keep] - reach > sure) & np.isfinite(nu[keep])  # every cell predicted whole
            part = np.flatnonzero(~all_whole)
            pk = keep[part]
            pred = s[pk, None] + nu[pk, None] * offs[None, :, 0] + nv[pk, None] * offs[None, :, 1]
        whole = np.zeros((keep.size, n * n), bool)
        whole[all_whole] = True
        whole[part] = pred > sure
        unsure = np.zeros_like(whole)
        unsure[part] = ~whole[part] & ~(pred < -sure)  # NaN predictions are traced in full
        u = (c[keep, None] + offs[None, :, 0]).ravel()
        v = (r[keep, None] + offs[None, :, 1]).ravel()
        wk = np.zeros(u.size)
        for cells, is_whole in ((np.flatnonzero(whole), True), (np.flatnonzero(unsure), False)):
            for k in range(0, cells.size, SAMPLES_PER_CHUNK):
                at = cells[k:k + SAMPLES_PER_CHUNK]
                wk[at] = _trace(camera, scene, u[at], v[at], h, coverage_only=coverage_only, interior=is_whole)
        w = np.zeros((c.size, n * n))
        w[keep] = wk.reshape(-1, n * n)
        out[i:i + per] = w
    return out.reshape(-1, n, n) if per_cell else out.sum(axis=1)


def _interior(camera: Camera, scene: _Scene, inner: NDArray[np.bool_], u0: int, v0: int, n: int) -> F64:
    """Signal of the pixels of ``inner`` (a mask over the box whose top-left pixel is (u0, v0); each of them
    and its 4 neighbours whole and lit), in row-major order: the n×n midpoint rule M of each pixel and of
    its neighbours, corrected by its leading error term with the 5-point Laplacian (eq. 5).  A pixel
    with a dark neighbour (none is, by the lighting bound of ``_lighting_class``) keeps M."""
    grid = np.pad(inner, 1)  # the box padded by one pixel on every side, addressed by flat index
    width = grid.shape[1]
    need = grid.copy()
    need[1:] |= grid[:-1]
    need[:-1] |= grid[1:]
    need[:, 1:] |= grid[:, :-1]
    need[:, :-1] |= grid[:, 1:]
    need = np.flatnonzero(need)
    r, c = np.divmod(need, width)
    m = np.zeros(grid.size)
    values = _accumulate(camera, scene, c + (u0 - 1), r + (v0 - 1), n, coverage_only=False, interior=True)
    m[need] = values
    if 4 * np.count_nonzero(inner) >= grid.size:  # dense: the stencil over the whole box by slicing, 2× faster
        m2 = m.reshape(grid.shape)
        core, up, down, left, right = m2[1:-1, 1:-1], m2[:-2, 1:-1], m2[2:, 1:-1], m2[1:-1, :-2], m2[1:-1, 2:]
    else:  # sparse (e.g. a ring): gathers at the pixels
        at = np.flatnonzero(grid)
        core, up, down, left, right = (m.take(at + step) for step in (0, -width, width, -1, 1))
    laplacian = up + down
    laplacian += left
    laplacian += right
    laplacian -= 4.0 * core
    if not np.all(values > 0):
        laplacian[(up <= 0) | (down <= 0) | (left <= 0) | (right <= 0)] = 0.0
    laplacian /= 24.0 * n * n  # M + Δ₅M / (24 n²)
    laplacian += core
    return laplacian[inner] if laplacian.ndim == 2 else laplacian


def _box(camera: Camera, scene: _Scene, pad: int, margin: float) -> tuple[int, int, int, int]:
    """Pixel box (u0, u1, v0, v1), end-exclusive, holding the limb plus ``margin`` px, clipped to the
    image extended by ``pad`` px; the whole extended image when the limb is not a finite ellipse."""
    lo_u, hi_u, lo_v, hi_v = -pad, camera.width + pad, -pad, camera.height + pad
    if scene.r[2] <= 0:
        return lo_u, hi_u, lo_v, hi_v
    try:
        ellipse = conic_to_ellipse(limb_conic(camera, scene.A, scene.r))
    except ValueError:  # limb cone wider than the image plane: hyperbola or parabola
        return lo_u, hi_u, lo_v, hi_v
    pts = ellipse.points(720)
    if camera.has_distortion:
        xn = np.stack([(pts[:, 0] - camera.cx) / camera.fx, (pts[:, 1] - camera.cy) / camera.fy], axis=-1)
        xd = camera.distort(xn)
        pts = np.stack([camera.fx * xd[:, 0] + camera.cx, camera.fy * xd[:, 1] + camera.cy], axis=-1)
    u0 = int(np.floor(pts[:, 0].min() - margin))
    u1 = int(np.ceil(pts[:, 0].max() + margin)) + 1
    v0 = int(np.floor(pts[:, 1].min() - margin))
    v1 = int(np.ceil(pts[:, 1].max() + margin)) + 1
    return max(u0, lo_u), min(u1, hi_u), max(v0, lo_v), min(v1, hi_v)


def _scene(camera, body, R_cam_from_body, r_cam_m, sun_dir_cam, sun_distance_m, surface, optics, exposure_s, qe):
    if not isinstance(camera, Camera):
        raise ValueError(f"camera must be an opnav.camera.Camera, got {type(camera).__name__}")
    if not isinstance(body, Body):
        raise ValueError(f"body must be an opnav.bodies.Body, got {type(body).__name__}")
    if not isinstance(surface, SurfaceConfig):
        raise ValueError(f"surface must be a SurfaceConfig, got {type(surface).__name__}")
    if not isinstance(optics, OpticsConfig):
        raise ValueError(f"optics must be an OpticsConfig, got {type(optics).__name__}")
    R = _check_vector("R_cam_from_body", R_cam_from_body, (3, 3))
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise ValueError("R_cam_from_body must be a proper rotation matrix (orthonormal, det +1)")
    r = _check_vector("r_cam_m", r_cam_m, (3,))
    sun = _check_vector("sun_dir_cam", sun_dir_cam, (3,))
    if abs(np.linalg.norm(sun) - 1.0) > 1e-6:
        raise ValueError(f"sun_dir_cam must be a unit vector, got norm {np.linalg.norm(sun):.9g}")
    if not (np.isfinite(sun_distance_m) and sun_distance_m > 0):
        raise ValueError(f"sun_distance_m must be > 0, got {sun_distance_m!r}")
    if not (np.isfinite(exposure_s) and exposure_s > 0):
        raise ValueError(f"exposure_s must be > 0 s, got {exposure_s!r}")
    if not (np.isfinite(qe) and 0 < qe <= 1):
        raise ValueError(f"quantum_efficiency must be in (0, 1], got {qe!r}")
    A = body.shape_matrix(R)
    Ar = A @ r
    c = float(r @ Ar - 1.0)
    if c <= 0:
        raise ValueError(f"r_cam_m puts the camera inside body {body.name!r}")
    irradiance = SOLAR_IRRADIANCE_1AU_W_M2 * (AU_M / sun_distance_m) ** 2
    photon_j = PLANCK_J_S * LIGHT_SPEED_M_S / optics.wavelength_m
    e_per_if_sr = irradiance / np.pi * optics.aperture_area_m2 * optics.transmission * qe * exposure_s / photon_j
    texture = None
    if surface.texture_amplitude > 0:
        sigma = surface.texture_scale * body.mean_radius_m / max(body.radii_m)  # in largest radii
        texture = _texture_lattice(int(surface.texture_seed), float(sigma))
    return _Scene(A, r, Ar, c, limb_cone(A, r), sun / np.linalg.norm(sun), R, surface,
                  float(e_per_if_sr), texture, max(body.radii_m),
                  min(body.radii_m) ** 2 / max(body.radii_m))


def _chunked(fn, cols: NDArray, rows: NDArray, n_out: int) -> tuple[NDArray, ...]:
    """Apply ``fn(cols, rows) -> tuple of (N,) arrays`` in batches of ``SAMPLES_PER_CHUNK`` pixels."""
    outs = [np.empty(cols.size, dtype=np.float64) for _ in range(n_out)]
    for i in range(0, cols.size, SAMPLES_PER_CHUNK):
        res = fn(cols[i:i + SAMPLES_PER_CHUNK], rows[i:i + SAMPLES_PER_CHUNK])
        for o, r in zip(outs, res):
            o[i:i + SAMPLES_PER_CHUNK] = r
    return tuple(outs)


def _centre_distance(camera: Camera, scene: _Scene, cols: NDArray, rows: NDArray) -> F64:
    """Signed limb distance of eq. (1) at pixel centres, px (positive inside)."""
    return _chunked(lambda c, r: (_limb_distance(camera, scene, c.astype(np.float64), r.astype(np.float64))[5],),
                    cols, rows, 1)[0]


def _centre_lighting(camera: Camera, scene: _Scene, cols: NDArray, rows: NDArray, scale: float):
    """(night, terminator) masks of :func:`_lighting_class` for cells ``scale`` px wide centred on
    the given points (``scale`` = 1 for pixels, the block size for blocks)."""
    def fn(c, r):
        night, term = _lighting_class(camera, scene, c, r, scale=scale)
        return night, term

    night, term = _chunked(fn, cols, rows, 2)
    return night.astype(bool), term.astype(bool)


def _render_body(camera: Camera, scene: _Scene, optics: OpticsConfig, pad: int, *,
                 coverage_only: bool) -> tuple[F64, int, int, tuple[NDArray, NDArray, F64] | None] | None:
    """Body signal, unblurred, on the traced box grown by ``pad`` px per side (zero outside the box), the
    image row and column of its top-left pixel, and the limb-band pixels cell by cell (their rows and columns in
    the grown box and sub-cell weights (M, n, n), for :func:`opnav.sim.psf.blur`; None with ``coverage_only`` or
    no limb pixel); None when nothing is traced.  The box lies within the image extended by ``pad`` px per side.

    Classification runs on blocks of ``BLOCK_PX``² pixels first: a block whose centre lies deep
    inside (s ≥ 2(near_limb_band_px + B/√2)) or well outside (s ≤ −(limb_band_px + B/√2); eq. 1
    underestimates outside distances) is decided whole, and only blocks near the limb are
    classified pixel by pixel; likewise for the night side and the terminator."""
    u0, u1, v0, v1 = _box(camera, scene, pad, optics.limb_band_px + 1.0)
    if u0 >= u1 or v0 >= v1:
        return None
    canvas = np.zeros((v1 - v0 + 2 * pad, u1 - u0 + 2 * pad))
    try:
        major, minor = conic_to_ellipse(limb_conic(camera, scene.A, scene.r)).semi_axes_px
    except ValueError:
        major = minor = np.inf
    band, near_band = optics.limb_band_px, optics.near_limb_band_px
    n_edge = optics.limb_supersample
    B = BLOCK_PX
    half = B / np.sqrt(2.0)
    shape = (v1 - v0, u1 - u0)  # the box; masks over it are 2-D, pixel lists row-major
    nby, nbx = -(-shape[0] // B), -(-shape[1] // B)
    bcols, brows = (g.ravel() for g in np.meshgrid(u0 + np.arange(nbx) * B + 0.5 * (B - 1),
                                                   v0 + np.arange(nby) * B + 0.5 * (B - 1)))

    def per_pixel(blk: NDArray) -> NDArray:  # a per-block array spread over the block's pixels
        return blk.reshape(nby, nbx).repeat(B, axis=0).repeat(B, axis=1)[:shape[0], :shape[1]]

    def pixels(mask: NDArray) -> tuple[NDArray, NDArray]:  # (cols, rows) of a box mask's pixels
        r, c = np.divmod(np.flatnonzero(mask), shape[1])
        return c + u0, r + v0

    margin = None if not np.isfinite(minor) else BAND_MARGIN_PX + 2.0 * (1.4 / minor + 0.4 * major / minor**2)
    if minor < SMALL_BODY_AXIS_PX:  # sample the whole box finely: sub-cells ≤ 1/16 of the minor axis
        margin = None
        s = np.zeros(shape)
        deep_blk = np.zeros(nby * nbx, bool)
        n_edge = int(min(64, max(n_edge, np.ceil(16.0 / max(minor, 1e-3)))))
        edge, inner = np.ones(shape, bool), np.zeros(shape, bool)
    else:
        s_blk = _centre_distance(camera, scene, bcols, brows)
        deep_blk = s_blk >= 2.0 * (near_band + half)
        out_blk = s_blk <= -(band + half)
        deep = per_pixel(deep_blk)
        s = np.where(deep, np.inf, -np.inf)
        todo = ~deep & ~per_pixel(out_blk)
        s[todo] = _centre_distance(camera, scene, *pixels(todo))
        edge, inner = np.abs(s) < band, s >= band
    terminator = np.zeros(shape, bool)
    if not coverage_only and np.any(inner):  # skip the night side (most of a crescent's box)
        night_blk, term_blk = np.zeros(nby * nbx, bool), np.ones(nby * nbx, bool)  # undecided: per pixel
        ub = np.flatnonzero(deep_blk)  # only deep blocks, where mu varies little across the block
        night_blk[ub], term_blk[ub] = _centre_lighting(camera, scene, bcols[ub], brows[ub], float(B))
        inner &= ~per_pixel(night_blk)
        mixed = inner & per_pixel(term_blk)  # blocks the terminator may cross: per pixel
        night, term = _centre_lighting(camera, scene, *pixels(mixed), 1.0)
        where = np.flatnonzero(mixed)
        inner.flat[where[night]] = False
        terminator.flat[where[term]] = True
    inner &= ~terminator
    near = inner & (s < near_band)
    inner &= ~near
    n_near = max(optics.supersample, optics.limb_supersample // 2)
    box = canvas[pad:pad + shape[0], pad:pad + shape[1]]
    if not coverage_only:  # eq. (5) for the interior and the near-limb pixels whose neighbours are whole
        fitted = near & (s >= (np.inf if margin is None else 1.0 + 1.0 / np.sqrt(2.0) + 2.0 * margin))
        for mask, n in ((inner, optics.supersample), (fitted, max(optics.supersample, 2, optics.limb_supersample // 4))):
            if np.any(mask):
                box[mask] = _interior(camera, scene, mask, u0, v0, n)
        inner = np.zeros_like(inner)
        near &= ~fitted
    tiers = ((inner, optics.supersample, True, None), (near, n_near, True, None),
             (terminator, optics.limb_supersample, True, None))
    for mask, n, interior, band_margin in tiers:
        if np.any(mask):
            box[mask] = _accumulate(camera, scene, *pixels(mask), int(n), coverage_only=coverage_only,
                                    interior=interior, margin=band_margin)
    cells = None
    if np.any(edge):  # the limb pixels, kept cell by cell for the PSF (eq. 6)
        cols, rows = pixels(edge)
        w = _accumulate(camera, scene, cols, rows, int(n_edge), coverage_only=coverage_only, margin=margin,
                        per_cell=not coverage_only)
        box[edge] = w if coverage_only else w.sum(axis=(1, 2))
        cells = None if coverage_only else (rows - v0 + pad, cols - u0 + pad, w)
    return canvas, v0 - pad, u0 - pad, cells


def _on_image(camera: Camera, body: tuple[F64, int, int] | None) -> F64:
    """An (H, W) image, zero but for the part of ``body`` (array, top row, left column) that falls on it."""
    image = np.zeros((camera.height, camera.width))
    if body is not None:
        a, top, left = body
        r0, c0 = max(top, 0), max(left, 0)
        r1, c1 = min(top + a.shape[0], camera.height), min(left + a.shape[1], camera.width)
        if r0 < r1 and c0 < c1:
            image[r0:r1, c0:c1] = a[r0 - top:r1 - top, c0 - left:c1 - left]
    return image


def render_coverage(
    camera: Camera,
    body: Body,
    R_cam_from_body: ArrayLike,
    r_cam_m: ArrayLike,
    *,
    optics: OpticsConfig | None = None,
) -> F64:
    """Fraction (H, W) of each pixel covered by the body's disk, with the renderer's sampling
    (eqs. 1–2) and no PSF: a segmentation truth mask with exact fractional limb pixels.

    Parameters
    ----------
    camera, body, R_cam_from_body, r_cam_m
        As :func:`render_signal`.
    optics : OpticsConfig, optional
        Only its sampling fields are used; default ``OpticsConfig()``.
    """
    optics = OpticsConfig() if optics is None else optics
    scene = _scene(camera, body, R_cam_from_body, r_cam_m, np.array([0.0, 0.0, -1.0]), AU_M, SurfaceConfig(),
                   optics, 1.0, 1.0)
    body = _render_body(camera, scene, optics, 0, coverage_only=True)
    return _on_image(camera, None if body is None else body[:3])


def _stars(camera: Camera, scene: _Scene, optics: OpticsConfig, exposure_s: float, qe: float,
           stars_dir_cam, stars_mag, stars_dir_inertial) -> tuple[StarTruth, F64, float]:
    """Stars to draw (in front, centre inside the image, not behind the body): truth, distorted
    pixel centres (N, 2) and the PSF sigma."""
    d = np.asarray(stars_dir_cam, dtype=np.float64)
    if d.ndim != 2 or d.shape[1] != 3 or not np.all(np.isfinite(d)):
        raise ValueError(f"stars_dir_cam must be a finite (N, 3) array, got shape {d.shape}")
    mag = np.asarray(stars_mag, dtype=np.float64).reshape(-1)
    if mag.shape[0] != d.shape[0] or not np.all(np.isfinite(mag)):
        raise ValueError(f"stars_mag must be N = {d.shape[0]} finite magnitudes, got shape {mag.shape}")
    if stars_dir_inertial is None:
        d_in = np.full(d.shape, np.nan)
    else:
        d_in = np.asarray(stars_dir_inertial, dtype=np.float64)
        if d_in.shape != d.shape:
            raise ValueError(f"stars_dir_inertial must have shape {d.shape}, got {d_in.shape}")
    sigma = optics.effective_star_sigma_px
    if not sigma > 0:
        raise ValueError("stars need a PSF: set optics.psf_sigma_px or optics.star_sigma_px > 0 (OpticsConfig)")
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    front = d[:, 2] > 0
    uv = np.full((d.shape[0], 2), np.nan)
    uv[front] = camera.project(d[front])
    t, disc = ray_ellipsoid(d, scene.A, scene.r)
    occulted = (disc >= 0) & (t > 0)
    keep = front & camera.in_image(np.nan_to_num(uv, nan=-1e9)) & ~occulted
    flux = star_photon_flux(mag[keep]) * optics.aperture_area_m2 * optics.transmission * qe * exposure_s
    ideal = (d[keep] / d[keep, 2:3] @ camera.K.T)[:, :2]
    return StarTruth(uv_px=ideal, flux_e=flux, dir_inertial=d_in[keep], magnitude=mag[keep]), uv[keep], sigma


def render_signal(
    camera: Camera,
    body: Body,
    R_cam_from_body: ArrayLike,
    r_cam_m: ArrayLike,
    sun_dir_cam: ArrayLike,
    sun_distance_m: float,
    *,
    surface: SurfaceConfig,
    optics: OpticsConfig,
    exposure_s: float,
    quantum_efficiency: float = 1.0,
    stars_dir_cam: ArrayLike | None = None,
    stars_mag: ArrayLike | None = None,
    stars_dir_inertial: ArrayLike | None = None,
) -> tuple[F64, StarTruth | None]:
    """Noise-free expected electrons of the body and stars, pixel-integrated and PSF-convolved.

    Parameters
    ----------
    camera : Camera
    body : Body
        Triaxial ellipsoid; its radii are along the body-fixed x, y, z axes.
    R_cam_from_body : array_like (3, 3)
        Rotation with v_cam = R v_body.
    r_cam_m : array_like (3,)
        Body centre in the camera frame, m.
    sun_dir_cam : array_like (3,)
        Unit vector from the body towards the Sun, camera frame.
    sun_distance_m : float
        Body–Sun distance, m (sets the irradiance 1361 W m⁻² (1 AU / d)²).
    surface : SurfaceConfig
    optics : OpticsConfig
    exposure_s : float
        Exposure time, s (> 0).
    quantum_efficiency : float
        Detector QE in (0, 1]; :func:`render_frame` passes ``sensor.quantum_efficiency``.
    stars_dir_cam : array_like (N, 3), optional
        Star directions in the camera frame (normalised here).
    stars_mag : array_like (N,), optional
        Their V magnitudes; required with ``stars_dir_cam``.
    stars_dir_inertial : array_like (N, 3), optional
        Inertial directions copied into the returned truth (NaN when omitted).

    Returns
    -------
    signal_e : ndarray (H, W), float64
        Expected electrons.  Deterministic: no random numbers are drawn.
    stars : StarTruth or None
        Stars drawn: ideal-pixel centres, total electrons of each (a star within ~4σ of the border
        loses the part that falls outside), directions and magnitudes.  None without stars.

    Raises
    ------
    ValueError
        On a bad parameter (named in the message), e.g. exposure_s ≤ 0 or the camera inside the body.
    """
    scene = _scene(camera, body, R_cam_from_body, r_cam_m, sun_dir_cam, sun_distance_m, surface, optics,
                   exposure_s, quantum_efficiency)
    sigma = optics.psf_sigma_px
    pad = int(np.ceil(PSF_TRUNCATE_SIGMAS * sigma)) if sigma > 0 else 0
    # traced one pixel beyond the kernel's reach, so that every pixel within it has both neighbours for its slope (eq. 6′)
    body = _render_body(camera, scene, optics, pad + 1 if sigma > 0 else 0, coverage_only=False)
    body_box = None if body is None else body[:3]
    if sigma > 0 and body is not None:  # zero beyond the box (grown by the kernel's half-width): blur only the box
        box, top, left, cells = body
        body_box = blur(box, sigma, pad, cells), top, left
    signal = _on_image(camera, body_box)
    if stars_dir_cam is None:
        if stars_mag is not None:
            raise ValueError("stars_mag given without stars_dir_cam")
        return signal, None
    if stars_mag is None:
        raise ValueError("stars_dir_cam given without stars_mag")
    truth, uv_drawn, star_sigma = _stars(camera, scene, optics, exposure_s, quantum_efficiency,
                                         stars_dir_cam, stars_mag, stars_dir_inertial)
    draw_stars(signal, uv_drawn, truth.flux_e, star_sigma)
    return signal, truth


def render_frame(
    camera: Camera,
    body: Body,
    R_cam_from_body: ArrayLike,
    r_cam_m: ArrayLike,
    sun_dir_cam: ArrayLike,
    sun_distance_m: float,
    *,
    surface: SurfaceConfig,
    optics: OpticsConfig,
    sensor: SensorConfig,
    rng: np.random.Generator,
    stars_dir_cam: ArrayLike | None = None,
    stars_mag: ArrayLike | None = None,
    stars_dir_inertial: ArrayLike | None = None,
) -> Rendered:
    """Render one exposure: :func:`render_signal` then the sensor model (``opnav.sim.sensor``).

    Parameters as :func:`render_signal`, with the exposure and QE taken from ``sensor`` and all
    noise drawn from ``rng`` (same generator state → same bytes).
    """
    if not isinstance(sensor, SensorConfig):
        raise ValueError(f"sensor must be a SensorConfig, got {type(sensor).__name__}")
    signal, stars = render_signal(
        camera, body, R_cam_from_body, r_cam_m, sun_dir_cam, sun_distance_m,
        surface=surface, optics=optics, exposure_s=sensor.exposure_s, quantum_efficiency=sensor.quantum_efficiency,
        stars_dir_cam=stars_dir_cam, stars_mag=stars_mag, stars_dir_inertial=stars_dir_inertial,
    )
    return Rendered(image=apply_sensor(signal, sensor, rng), signal_e=signal, stars=stars)
