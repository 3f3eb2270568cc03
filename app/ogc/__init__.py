"""OGC API Features (Part 1: Core, GeoJSON) under ``/ogc``: the map layers of app/maplayers as
collections, for the GIS tools road agencies use (QGIS, ArcGIS Pro, GDAL/OGR, FME)."""
