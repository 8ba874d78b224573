"""pcvr's processes: loader, lod, render, interaction, launcher, and the desktop ui."""
