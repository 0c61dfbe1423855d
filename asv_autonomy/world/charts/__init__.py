"""Charts from files: IHO S-57 ENC cells and vector coastline / depth data.

``spec.py`` (no heavy imports) describes what to load and the area to rasterise;
``sources.py`` reads the files (GDAL's S-57 driver through pyogrio, CRS through pyproj)
into features in WGS84; ``raster.py`` rasterises them (rasterio) around a datum into
the same :class:`~asv_autonomy.world.chart.Chart` a hand-drawn scene makes, and keeps
the rasters in a disk cache keyed by the files' content.  docs/charts.md has the table
of S-57 object classes and how each is treated.

The readers are the optional extra ``asv-autonomy[charts]``; without it the shipped
TOML scenes work as before and a chart source gets a clear error.
"""

from asv_autonomy.world.charts.spec import ChartError, ChartSpec, SourceSpec, charts_available, require_chart_libs

__all__ = ["ChartError", "ChartSpec", "SourceSpec", "charts_available", "require_chart_libs"]
