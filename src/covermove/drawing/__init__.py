"""Drawing: the shared figure style, trajectory and environment figures, animated crossings, the environments'
renderer and the learning curves. Matplotlib is imported on first use (:func:`covermove.drawing.style.matplotlib`).
"""
