"""Image operators shared by the extraction methods and the star detector (no limb or simulator logic)."""

from opnav._lazy import attach

__all__, __getattr__, __dir__ = attach(__name__, {
    "opnav.image.gradient": ["EdgeCandidates", "PREWITT_H", "PREWITT_V", "bilinear", "edge_candidates", "prewitt"],
    "opnav.image.directional_derivative": ["hessian", "hessian_at", "sdd", "sdd_extrema"],
    "opnav.image.energy_deviation": ["edge_center", "energy_center", "energy_center_gradient", "quadratic_edge"],
    "opnav.image.image_derivative": ["ImageGradient", "image_gradient"],
    "opnav.image.noise": ["background_stats"],
    "opnav.image.patches": ["gather_patches"],
    "opnav.image.ring_filter": ["ring_filter", "ring_kernel", "ring_noise_gain"],
    "opnav.image.clipped_sky": ["SkyFloor", "censored_moments", "sky_floor"],
})
