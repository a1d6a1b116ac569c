"""mrgnet's training tool: the PyTorch reference model of MRG-Net, JIGSAWS loading, LOUO
training, and export of weights and golden test vectors for the engine.

Run it as ``python -m tools <command>``; ``python -m tools --help`` lists the commands.
"""

from . import pin

# Before any module of the tool imports torch (tools/pin.py says why).
pin.apply()
