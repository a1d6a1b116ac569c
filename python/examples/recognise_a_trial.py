# %% [markdown]
# # Recognising the gestures of a JIGSAWS trial with mrgnet
#
# Run it as a script (`python python/examples/recognise_a_trial.py`) or cell by cell in an
# editor that knows `# %%` cells. It needs the package (`pip install ./python`), matplotlib, and
# the JIGSAWS data beside the checkout (or its path in MRGNET_DATA). It writes
# `ribbon.png` next to where it runs.

# %%
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import mrgnet

root = Path(__file__).resolve().parents[2]
data = Path(os.environ.get("MRGNET_DATA", root.parent / "shared" / "jigsaws"))
engine = mrgnet.Engine()
print(engine.adapter)
model = engine.load(root / "weights" / "mrgnet_suturing_features.safetensors")
print(model)

# %% [markdown]
# ## Predict a whole trial

# %%
trial = mrgnet.jigsaws.load_trial(data, "Suturing_B001")
p = model.predict(trial)
print(f"{len(p.labels)} rows, {len(p.segments)} segments; metrics: {p.metrics}")

# %% [markdown]
# ## The ribbon: the truth above, the prediction below, one colour per gesture

# %%
gestures = model.info["gestures"]
colours = plt.get_cmap("tab20", len(gestures))
fig, ax = plt.subplots(figsize=(12, 1.8))
for y, segments in [(0, p.segments), (1, trial.truth)]:
    for start, end, g in segments:
        ax.broken_barh([(start / 30.0, (end - start + 1) / 30.0)], (y - 0.4, 0.8), color=colours(gestures.index(g)))
ax.set_yticks([0, 1], ["predicted", "truth"])
ax.set_xlabel("seconds")
# The shipped model was trained on every trial, this one included: a LOUO fold's weights give
# the honest figure (docs/results.md).
ax.set_title(f"{trial.name}: accuracy {p.metrics['accuracy']:.1f}, edit {p.metrics['edit']:.1f} (a training trial)")
handles = [plt.Line2D([], [], color=colours(i), lw=6, label=g) for i, g in enumerate(gestures)]
ax.legend(handles=handles, ncol=len(gestures), loc="upper center", bbox_to_anchor=(0.5, -0.6), frameon=False)
fig.savefig("ribbon.png", dpi=120, bbox_inches="tight")
print("wrote ribbon.png")

# %% [markdown]
# ## Live: one 30 Hz frame at a time

# %%
live = engine.load(root / "weights" / "mrgnet_suturing_causal_features.safetensors")
stream = live.stream()
stride = live.info["feature_stride"]
finals = []
for i in range(min(len(trial.kinematics), len(trial.features) * stride)):
    finals += stream.push(trial.kinematics[i], trial.features[i // stride])
finals += stream.finish()
print(f"{len(finals)} labels streamed; the first: {finals[0]['gesture']} at {finals[0]['time_s']:.1f} s")
