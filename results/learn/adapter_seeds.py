"""The docs' SB3 DQN and TorchQAdapter examples (docs/training.md) run as written, with their seed 2 replaced by 0-4.

Run from the repository root: ``python results/learn/adapter_seeds.py``; prints, per example and seed,
the collisions, the goal rate from the six starts and the wall seconds (one torch thread, as the tests run them).
"""

import re
import subprocess
import sys
from pathlib import Path

blocks = re.findall(r"```python\n(.*?)```", Path("docs/training.md").read_text(), re.S)
examples = {
    "sb3": next(b for b in blocks if "SB3DQNAdapter.load(path)" in b),
    "torch": next(b for b in blocks if "TorchQAdapter.from_view(q, view)" in b),
}
for seed in range(5):
    for name, block in examples.items():
        for old in ("seed=2", "manual_seed(2)", "default_rng(2)"):
            block = block.replace(old, old.replace("2", str(seed)))
        code = (
            "import time, torch\ntorch.set_num_threads(1)\n_t = time.perf_counter()\n"
            + block
            + f"\nprint('{name} seed "
            f"{seed}:', runs.summary()['collisions'], runs.summary()['goal_rate'], f'{{time.perf_counter() - _t:.1f}} s')\n"
        )
        subprocess.run([sys.executable, "-c", code], check=False)
