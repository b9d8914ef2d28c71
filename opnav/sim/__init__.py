"""The simulator: scenario files → rendered, noisy frames with analytic truth (never imported by ``opnav.limb``)."""

from opnav._lazy import attach

__all__, __getattr__, __dir__ = attach(__name__, {
    "opnav.sim.scenario": ["Scenario", "ScenarioError", "load_scenario", "parse_scenario", "with_overrides"],
    "opnav.sim.simulator": ["SimulationError", "dataset_info", "plan_simulation", "simulate", "simulate_frame"],
    "opnav.sim.render": ["OpticsConfig", "Rendered", "SurfaceConfig", "render_coverage", "render_frame", "render_signal"],
    "opnav.sim.sensor": ["SensorConfig", "apply_sensor"],
    "opnav.sim.starfield": ["draw_stars", "random_catalog", "star_photon_flux"],
    "opnav.sim.trajectory": ["Trajectory", "flyby_trajectory", "sample_trajectory", "straight_trajectory"],
    "opnav.sim.ephemeris": ["SunGeometry", "sun_from_body"],
    "opnav.sim.pointing": ["look_at", "perturb_attitude"],
    "opnav.sim.crlb": ["BodyBound", "CenterBound", "body_bound", "center_bound"],
    "opnav.sim.limb_scenarios": ["LimbScenario", "Scene", "noisy_image", "reference_signal"],
})
