"""Input and output: result variables, Datasets and NetCDF files, figures, generated reference docs."""
