# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # From a sweep log to a fitted model and a Bode plot
#
# The reference log `logs/helicopter-sweep.mcap` is a stepped-sine sweep of seed 003's
# range-1 elevation model `b / (s² + a1 s + a2)` (a1 = 0.061824, a2 = 0.2890, b = 0.1613)
# at 10 Hz with 1 mrad measurement noise. This notebook does what `rig identify` does,
# step by step (on another sweep log, set `LOG`: the cell tagged `parameters`, as papermill
# does; the comparisons with range 1 below then say how far that plant is from it).

# %%
import math
from pathlib import Path

from identification.logid import identification_report, identify_sweep, time_domain_label
from identification.plot import bode_plot
from rig import logread

ROOT = Path.cwd()
while not (ROOT / "logs").is_dir() and ROOT != ROOT.parent:
    ROOT = ROOT.parent

# %% tags=["parameters"]
LOG = ROOT / "logs" / "helicopter-sweep.mcap"

# %%
log = logread.read(LOG)
print(log.meta("experiment")["settle_source"])

# %% [markdown]
# The plan's record windows are already settled; one FRF point per frequency, with its
# coherence. The fit uses the FRF with the command's zero-order hold divided out.

# %%
ident = identify_sweep(log, order=(0, 2), fit_delay=False)
for f, h, c in zip(ident.frf_plant.freq_hz, ident.frf_plant.h, ident.frf_plant.coherence):
    print(f"{f:7.4f} Hz  |H| {abs(h):7.4f}  phase {math.degrees(math.atan2(h.imag, h.real)):8.2f}°  coherence {c:.4f}")

# %%
so = ident.fit.second_order
truth = {"k": 0.1613 / 0.2890, "wn_rad_s": math.sqrt(0.2890), "rho": 0.061824 / (2 * math.sqrt(0.2890))}
results = {
    "k": (so.k, so.k_std),
    "wn_rad_s": (so.wn_rad_s, so.wn_std),
    "rho": (so.rho, so.rho_std),
}
for name, (value, std) in results.items():
    print(f"{name:9s} {value:.5f} ± {std:.5f}   true {truth[name]:.5f}   ({(value - truth[name]) / std:+.1f} σ)")
print(f"fit {time_domain_label(ident.fit_percent, ident.unstable_poles)} on the record windows")  # an unstable fit: not scored

# %%
report = identification_report(ident)
fig = bode_plot(ident.frf_plant, ident.fit, title="helicopter range 1", labels=["fit 0/2"])
print("RESULT wn_rad_s", round(report["model"]["params"]["wn_rad_s"], 4))
