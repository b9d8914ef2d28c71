import numpy as np
import pytest
from scipy.stats import poisson

from opnav.sim.sensor import SensorConfig, apply_sensor, hot_pixel_map


def _flat(value, shape=(512, 512)):
    return np.full(shape, float(value))


@pytest.mark.parametrize("shot", [True, False])
def test_flat_field_mean_and_variance_follow_the_photon_transfer_relations(shot):
    s = SensorConfig(gain_e_per_dn=2.5, read_noise_e=12.0, bias_dn=150.0, bits=16, full_well_e=1e5, shot_noise=shot)
    img = apply_sensor(_flat(4000.0), s, np.random.default_rng(0)).astype(np.float64)
    assert img.mean() == pytest.approx(4000.0 / 2.5 + 150.0, abs=0.1)
    var = ((4000.0 if shot else 0.0) + 12.0**2) / 2.5**2 + 1.0 / 12.0  # + rounding
    n = img.size
    assert img.var() == pytest.approx(var, rel=4.0 * np.sqrt(2.0 / n))


def test_bias_only_with_no_signal_or_noise():
    s = SensorConfig(read_noise_e=0.0, bias_dn=321.0)
    assert np.all(apply_sensor(_flat(0.0, (16, 16)), s, np.random.default_rng(0)) == 321)


@pytest.mark.parametrize("bits", [12, 16])
def test_saturation_clips_at_adc_range_and_full_well(bits):
    adc = SensorConfig(bits=bits, gain_e_per_dn=50.0, full_well_e=1e7, read_noise_e=5.0)
    img = apply_sensor(_flat(1e9, (32, 32)), adc, np.random.default_rng(1))
    assert img.dtype == np.uint16 and np.all(img == 2**bits - 1)
    well = SensorConfig(bits=bits, gain_e_per_dn=1.0, full_well_e=3000.0, read_noise_e=0.0, bias_dn=10.0)
    img = apply_sensor(_flat(1e6, (32, 32)), well, np.random.default_rng(1))
    assert np.all(img == 3010)


def test_hot_pixels_are_a_fixed_pattern_and_cosmic_rays_are_per_frame():
    s = SensorConfig(read_noise_e=0.0, shot_noise=False, hot_pixel_fraction=0.01, hot_pixel_e=5000.0,
                     cosmic_rays_per_frame=20.0, cosmic_ray_e=4000.0, bits=16)
    hot = hot_pixel_map((200, 200), s)
    assert np.count_nonzero(hot) == 400
    a = apply_sensor(_flat(0.0, (200, 200)), s, np.random.default_rng(1)).astype(int) - 100
    b = apply_sensor(_flat(0.0, (200, 200)), s, np.random.default_rng(2)).astype(int) - 100
    assert np.all(a[hot > 0] >= 2500) and np.all(b[hot > 0] >= 2500)  # same pixels in every frame
    ray_a, ray_b = (a > 0) & (hot == 0), (b > 0) & (hot == 0)
    assert ray_a.sum() > 20 and ray_b.sum() > 20 and not np.array_equal(ray_a, ray_b)
    quiet = SensorConfig(read_noise_e=0.0, shot_noise=False)
    assert np.all(apply_sensor(_flat(0.0, (200, 200)), quiet, np.random.default_rng(1)) == 100)


def test_same_seed_same_bytes():
    s = SensorConfig(hot_pixel_fraction=1e-3, cosmic_rays_per_frame=4.0)
    sig = np.random.default_rng(5).uniform(0, 3000, size=(64, 80))
    a = apply_sensor(sig, s, np.random.default_rng(9))
    b = apply_sensor(sig, s, np.random.default_rng(9))
    c = apply_sensor(sig, s, np.random.default_rng(10))
    assert a.tobytes() == b.tobytes() and a.tobytes() != c.tobytes()


@pytest.mark.parametrize(
    "field, value",
    [("bits", 14), ("exposure_s", -0.1), ("gain_e_per_dn", 0.0), ("read_noise_e", -1.0), ("full_well_e", 0.0),
     ("quantum_efficiency", 1.5), ("hot_pixel_fraction", 1.0)],
)
def test_bad_sensor_parameters_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        SensorConfig(**{field: value})


def test_bad_signal_is_rejected():
    with pytest.raises(ValueError, match="signal_e"):
        apply_sensor(np.zeros(5), SensorConfig(), np.random.default_rng(0))
    with pytest.raises(ValueError, match="signal_e"):
        apply_sensor(-np.ones((4, 4)), SensorConfig(), np.random.default_rng(0))



def _dense_sensor(signal, sensor, rng, *, cosmic=True):
    """Eqs. (1)-(6) written densely: Poisson of every pixel below the threshold (zero elsewhere), the normal
    approximation for the rest, a full cosmic-ray image added to all of them."""
    from opnav.sim.sensor import POISSON_NORMAL_THRESHOLD_E, cosmic_ray_hits, hot_pixel_indices

    e = signal.copy()
    e.flat[hot_pixel_indices(signal.shape, sensor)] += sensor.hot_pixel_e
    bright = e >= POISSON_NORMAL_THRESHOLD_E
    shot = rng.poisson(np.where(bright, 0.0, e)).astype(np.float64)
    shot[bright] = np.rint(e[bright] + np.sqrt(e[bright]) * rng.standard_normal(np.count_nonzero(bright)))
    e = shot
    hits = np.zeros(signal.shape)
    pixels, deposit = cosmic_ray_hits(signal.shape, sensor, rng)
    hits.flat[pixels] = deposit
    e = e + hits if cosmic else e
    z = rng.standard_normal(e.shape, dtype=np.float32)
    z *= np.float32(sensor.read_noise_e)
    e = np.minimum(e.astype(np.float32), np.float32(sensor.full_well_e)) + z
    dn = e / np.float32(sensor.gain_e_per_dn) + np.float32(sensor.bias_dn)
    return np.clip(np.rint(dn), 0, sensor.max_dn).astype(np.uint16)


@pytest.mark.parametrize("read_noise", [10.0, 0.0])
def test_sparse_shot_noise_and_cosmic_rays_equal_the_dense_draws(read_noise):
    """apply_sensor draws shot noise only for non-zero means (a zero mean draws nothing), stores electrons
    only where they are non-zero and adds cosmic rays pixel-sparse (on lit and on dark pixels); its bytes
    equal the dense formulation, also for a Fortran-ordered signal, with and without read noise."""
    from opnav.sim.sensor import apply_sensor

    sensor = SensorConfig(hot_pixel_fraction=1e-3, cosmic_rays_per_frame=30.0, bits=16, read_noise_e=read_noise,
                          full_well_e=4500.0)
    signal = np.zeros((64, 80))
    signal[10:40, 20:60] = np.random.default_rng(1).uniform(0.0, 5000.0, (30, 40))
    signal[50, 5] = 3.5  # a faint pixel (Poisson's small-mean branch)
    dense = _dense_sensor(signal, sensor, np.random.default_rng(9))
    assert not np.array_equal(dense, _dense_sensor(signal, sensor, np.random.default_rng(9), cosmic=False))
    hit = dense != _dense_sensor(signal, sensor, np.random.default_rng(9), cosmic=False)
    assert np.any(hit & (signal == 0)) and np.any(hit & (signal > 0))  # hits on dark and on lit pixels
    for sig in (signal, np.asfortranarray(signal)):
        np.testing.assert_array_equal(apply_sensor(sig, sensor, np.random.default_rng(9)), dense)


def test_sensor_with_dark_current_equals_the_dense_draws():
    """With dark current every pixel is lit: the dense path, the same bytes as the dense formulation."""
    from opnav.sim.sensor import apply_sensor

    sensor = SensorConfig(hot_pixel_fraction=1e-3, cosmic_rays_per_frame=30.0, bits=16, dark_current_e_per_s=2e5)
    signal = np.random.default_rng(2).uniform(0.0, 3000.0, (48, 40))
    signal[:10] = 0.0
    dark = signal + sensor.dark_current_e_per_s * sensor.exposure_s
    np.testing.assert_array_equal(apply_sensor(signal, sensor, np.random.default_rng(4)),
                                  _dense_sensor(dark, sensor, np.random.default_rng(4)))


@pytest.mark.parametrize("offset", [-0.5, 0.0, 0.5])
def test_shot_noise_at_the_normal_threshold_has_poisson_mean_and_variance(offset):
    """Just below the threshold the draw is Poisson, at and above it the rounded normal of eq. (2'):
    either way integer electrons with mean λ and variance λ (+ 1/12 for the normal, below the
    sampling error) and the frequency of each count within λ ± 100 equal to Poisson's pmf within 4
    sampling errors, so the two branches join without a step."""
    from opnav.sim.sensor import POISSON_NORMAL_THRESHOLD_E

    lam = POISSON_NORMAL_THRESHOLD_E + offset
    s = SensorConfig(gain_e_per_dn=1.0, read_noise_e=0.0, bias_dn=0.0, bits=16, full_well_e=1e5)
    e = apply_sensor(_flat(lam), s, np.random.default_rng(3)).astype(np.float64)
    n = e.size
    assert e.mean() == pytest.approx(lam, abs=4.0 * np.sqrt(lam / n))
    assert e.var() == pytest.approx(lam, abs=4.0 * lam * np.sqrt(2.0 / n))
    assert np.array_equal(e, np.rint(e))
    k = np.arange(int(lam) - 100, int(lam) + 101)
    freq = np.array([np.count_nonzero(e == j) for j in k]) / n
    assert np.abs(freq - poisson.pmf(k, lam)).max() < 4.0 * np.sqrt(poisson.pmf(int(lam), lam) / n)
