"""Compiled per-pixel update of the event simulator over one sample interval [t0, t1].

Per pixel (docs/sensors.md gives the sources of each step):
  1. u = log(log_eps + I) of the new sample (ESIM's log image), or with lin_log_dn > 0 v2e's lin-log of 255 I: linear
     below lin_log_dn, log above.
  2. Photoreceptor: first-order low-pass y of u with time constant 1 / (2 pi cutoff s(I)), s(I) = (255 I + 20) / 275
     (v2e's intensity-dependent bandwidth). u is taken as linear between samples and the filter is integrated exactly
     for that input, so the result does not depend on how finely the interval is sampled.
  3. Leak: the reference level drifts down at leak_rate * C_on per second (v2e), which fires ON events on a static
     pixel at about leak_rate.
  4. Shot noise: with probability 1 - exp(-r dt), r = shot_noise_hz (1 - 0.75 s(I)) weighted by the pixel's
     nominal/actual thresholds (v2e), one noise event at a uniform time in the interval, after which the reference
     level is reset to the photoreceptor value (v2e's memorise-on-noise).
  5. Crossings: between samples y and the reference are linear in time, so every crossing of +C_on / -C_off by
     d = y - reference gets its own interpolated timestamp, and each moves the reference by one threshold (ESIM).
  6. Refractory: an event closer than refractory_us to the pixel's previous emitted event is dropped, the reference
     still moves (ESIM). With refractory_holds (v2e) the reference does not move over it: the pixel fires when its
     window ends if it is still a threshold away from the reference, else later at the next crossing.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from echo_data.sensors.counter_rng import uniform

NEVER_US = -(1 << 62)  # last-event time of a pixel that has not fired: t - NEVER_US passes any refractory check
LEAK_JITTER_FRACTION = 0.1  # v2e's leak_jitter_fraction: per-sample std of the leak rate, relative
SHOT_NOISE_BRIGHT_FACTOR = 0.25  # v2e's SHOT_NOISE_INTEN_FACTOR: shot-noise rate at full intensity, relative
_LEAK_JITTER_HALF_WIDTH = LEAK_JITTER_FRACTION * math.sqrt(3.0)  # uniform jitter with that std
_DRAWS_PER_PIXEL = 4  # counter slots per pixel and sample: leak jitter, noise occurrence, noise time, noise polarity


@numba.njit(cache=True, nogil=True)
def bandwidth_scale(intensity):
    """v2e's rescale_intensity_frame on linear intensity: photoreceptor speed relative to full white."""
    return (255.0 * intensity + 20.0) / 275.0


@numba.njit(cache=True, nogil=True)
def pixel_input(intensity, log_eps, lin_log_dn):
    """What the pixel compares for linear intensity I: log(log_eps + I), or with lin_log_dn > 0 v2e's lin_log of
    x = 255 I (x ln(knee) / knee up to the knee, ln x above: continuous at the knee)."""
    if lin_log_dn > 0.0:
        x = 255.0 * intensity
        return x * (math.log(lin_log_dn) / lin_log_dn) if x <= lin_log_dn else math.log(x)
    return math.log(log_eps + intensity)


@numba.njit(cache=True, nogil=True)
def input_image(frame, log_eps, lin_log_dn):
    """(H, W) float64 pixel_input of an (H, W) linear intensity frame."""
    out = np.empty(frame.shape, np.float64)
    for i in range(frame.shape[0]):
        for j in range(frame.shape[1]):
            out[i, j] = pixel_input(np.float64(frame[i, j]), log_eps, lin_log_dn)
    return out


@numba.njit(cache=True, nogil=True)
def _held_crossings(d_start, d_end, s_start, s_end, c_up, c_down, t0_us, dt_us, refractory_us, last,
                    ev_t, ev_x, ev_y, ev_p, n, x, y):
    """v2e's refractory semantics on one segment where d = y - reference runs linearly from d_start to d_end:
    an event fires at the first time, no sooner than refractory_us after the previous one, at which d is a
    threshold (c_up above, c_down below) away from the reference; the reference then moves by that threshold.
    Returns (reference shift, last event time, events counted)."""
    shift = 0.0
    span = s_end - s_start
    slope = (d_end - d_start) / span if span > 0.0 else 0.0  # d per unit of s
    if span <= 0.0:
        d_start = d_end
    t_start = t0_us + np.int64(math.floor(s_start * dt_us + 0.5))
    t_end = t0_us + np.int64(math.floor(s_end * dt_us + 0.5))
    while True:
        t_allow = last + refractory_us
        s = s_start
        if t_allow > t_start:
            if t_allow > t_end:
                break
            s = min(s_end, (t_allow - t0_us) / dt_us)
        d = d_start + slope * (s - s_start) - shift
        if d >= c_up:
            polarity = 1
        elif d <= -c_down:
            polarity = -1
        else:  # not past a threshold now: the next crossing in the direction d moves, if within the segment
            if slope > 0.0:
                level, polarity = c_up, 1
            elif slope < 0.0:
                level, polarity = -c_down, -1
            else:
                break
            s = s_start + (level + shift - d_start) / slope
            if s > s_end:
                break
        t = max(t0_us + np.int64(math.floor(s * dt_us + 0.5)), t_allow)
        if t > t_end:
            break
        if n < ev_t.shape[0]:
            ev_t[n], ev_x[n], ev_y[n], ev_p[n] = t, x, y, polarity
        n += 1
        last = t
        shift += c_up if polarity > 0 else -c_down
    return shift, last, n


@numba.njit(cache=True, nogil=True)
def advance_pixels(frame, t0_us, t1_us, log_eps, lin_log_dn, cutoff_hz, shot_noise_hz, refractory_us,
                   refractory_holds, c_on, c_off, leak_rate_hz, shot_on_weight, shot_off_weight, noise_key,
                   log_in, log_lp, ref, last_t, new_log_in, new_log_lp, new_ref, new_last_t,
                   ev_t, ev_x, ev_y, ev_p):
    """Advance every pixel from t0_us to t1_us with the new sample `frame` (H, W) float32 linear intensity.

    State (H, W): log_in = log(eps + I) of the previous sample, log_lp = photoreceptor output, ref = reference level
    (float64), last_t = last emitted event (int64 us); the updated state goes to the new_* arrays, the inputs are not
    modified. Events go to ev_* in pixel order, each pixel's in time order; writes stop at the buffers' length.
    Returns (events produced, pixels with negative or non-finite intensity). A caller that gets more events than
    its buffers hold calls again with bigger ones: the result is the same.
    """
    height, width = frame.shape
    dt_us = t1_us - t0_us
    dt_s = dt_us * 1e-6
    filter_rate = 2.0 * math.pi * cutoff_hz * dt_s
    capacity = ev_t.shape[0]
    n = 0
    invalid = 0
    for i in range(height):
        for j in range(width):
            intensity = np.float64(frame[i, j])
            u0 = log_in[i, j]
            y0 = log_lp[i, j]
            r = ref[i, j]
            last = last_t[i, j]
            if not (intensity >= 0.0 and intensity < np.inf):
                invalid += 1
                new_log_in[i, j] = u0
                new_log_lp[i, j] = y0
                new_ref[i, j] = r
                new_last_t[i, j] = last
                continue
            u1 = pixel_input(intensity, log_eps, lin_log_dn)
            scale = bandwidth_scale(intensity)
            if cutoff_hz > 0.0:
                alpha = filter_rate * scale  # dt / tau
                decay = math.exp(-alpha)
                gain = (1.0 - decay) / alpha if alpha > 1e-6 else 1.0 - 0.5 * alpha  # (1 - exp(-alpha)) / alpha
                y1 = u1 - (u1 - u0) * gain + (y0 - u0) * decay
            else:
                y1 = u1
            slot = (i * width + j) * _DRAWS_PER_PIXEL
            leak = 0.0
            if leak_rate_hz[i, j] > 0.0:
                jitter = _LEAK_JITTER_HALF_WIDTH * (2.0 * uniform(noise_key, slot) - 1.0)
                leak = dt_s * leak_rate_hz[i, j] * (1.0 + jitter) * c_on[i, j]
            s_noise = 1.0
            noise_polarity = 0
            if shot_noise_hz > 0.0:
                rate = shot_noise_hz * (1.0 + (SHOT_NOISE_BRIGHT_FACTOR - 1.0) * scale)
                rate_on = 0.5 * rate * shot_on_weight[i, j]
                rate_off = 0.5 * rate * shot_off_weight[i, j]
                expected = (rate_on + rate_off) * dt_s
                # P(at least one noise event) = 1 - exp(-expected); its series is exact to 1e-9 relative below 0.01
                chance = expected * (1.0 - 0.5 * expected * (1.0 - expected / 3.0)) if expected < 0.01 else \
                    -math.expm1(-expected)
                if uniform(noise_key, slot + 1) < chance:
                    s_noise = uniform(noise_key, slot + 2)
                    noise_polarity = 1 if uniform(noise_key, slot + 3) * (rate_on + rate_off) < rate_on else -1
            y_noise = y1 if noise_polarity == 0 else y0 + (y1 - y0) * s_noise
            # d = y - reference is linear in time between samples; segment 0 runs to the noise event (or the end),
            # segment 1 from the noise event, after which the reference restarts at the photoreceptor value.
            d_start, d_end, s_start, s_end = y0 - r, y_noise - r + leak * s_noise, 0.0, s_noise
            for segment in range(2):
                polarity, k = 1, 0
                if refractory_holds:
                    shift, last, n = _held_crossings(d_start, d_end, s_start, s_end, c_on[i, j], c_off[i, j], t0_us,
                                                     dt_us, refractory_us, last, ev_t, ev_x, ev_y, ev_p, n, j, i)
                elif d_end != d_start:
                    if d_end > d_start:
                        c, a, b = c_on[i, j], d_start, d_end
                    else:
                        c, a, b, polarity = c_off[i, j], -d_start, -d_end, -1
                    while (k + 1) * c <= b:  # crossing k+1 at distance (k+1) c from the reference level
                        k += 1
                        s = s_start + (k * c - a) / (b - a) * (s_end - s_start)
                        t = t0_us + np.int64(math.floor(s * dt_us + 0.5))
                        if t - last >= refractory_us:
                            if n < capacity:
                                ev_t[n], ev_x[n], ev_y[n], ev_p[n] = t, j, i, polarity
                            n += 1
                            last = t
                    shift = polarity * k * c
                else:
                    shift = 0.0
                if noise_polarity == 0:
                    r = r - leak + shift
                    break
                if segment == 1:
                    r = y_noise - leak * (1.0 - s_noise) + shift
                    break
                t = t0_us + np.int64(math.floor(s_noise * dt_us + 0.5))
                if t - last >= refractory_us:
                    if n < capacity:
                        ev_t[n], ev_x[n], ev_y[n], ev_p[n] = t, j, i, noise_polarity
                    n += 1
                    last = t
                d_start, d_end, s_start, s_end = 0.0, y1 - y_noise + leak * (1.0 - s_noise), s_noise, 1.0
            new_log_in[i, j] = u1
            new_log_lp[i, j] = y1
            new_ref[i, j] = r
            new_last_t[i, j] = last
    return n, invalid
