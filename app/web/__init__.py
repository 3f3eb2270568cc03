"""The map page (``GET /``) and the pictures it shows: Leaflet from the xstatic-leaflet
package, the page's own HTML, JS and CSS in ``static/``, and the profile across an anomaly
drawn from the stored profile of a trip that saw it."""
