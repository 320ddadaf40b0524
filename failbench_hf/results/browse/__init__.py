"""``failbench browse``: a folder of static pages to look at samples and at what detectors answered.

* :mod:`.folder`: :func:`build_browser`, the command's entry, and the output folder it writes;
* :mod:`.runs`: the runs it shows, their answers joined to the dataset, the ``--filter``
  selection (:func:`parse_filter`);
* :mod:`.thumbs`: a sample's pictures, decoded once and written as thumbnails;
* :mod:`.pages`: the HTML of the index and of each sample's page.
"""

from .folder import BrowseResult, build_browser
from .runs import BrowseError, Filter, parse_filter

__all__ = ["BrowseError", "BrowseResult", "Filter", "build_browser", "parse_filter"]
