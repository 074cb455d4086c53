"""MuJoCo in the loop: MJCF composition and tiling (`mjcf`), the dynamics behind one seam
(`dynamics`: the grid's lattice in `grid`, bodies with mass in `physical`), the batched
shell (`batched`) and the PettingZoo env (`pettingzoo`)."""
