"""Figures drawn with OpenCV: chart furniture (axes), line and bar charts, image grids and PNGs."""
