//! Image-state dataset collection (the paper's eq. 1), training pairs and the on-disk formats.
