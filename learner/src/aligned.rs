//! 64-byte aligned buffers for the passes' operands and the networks' bf16 copies.

/// A buffer whose first element is 64-byte aligned wherever the allocator puts it: MKL may
/// round a product differently with other alignments of its operands, and runs must not
/// depend on where a buffer landed.
#[derive(Debug, Default)]
pub struct Aligned<T = f32> {
    v: Vec<T>,
    off: usize,
    len: usize,
}

impl<T: Copy + Default> Aligned<T> {
    /// Resizes to `n` zeros.
    pub fn fit(&mut self, n: usize) {
        let lanes = 64 / size_of::<T>();
        self.v.clear();
        self.v.resize(n + lanes, T::default());
        let misalign = (self.v.as_ptr() as usize / size_of::<T>()) % lanes;
        self.off = (lanes - misalign) % lanes;
        self.len = n;
    }
}

impl<T> std::ops::Deref for Aligned<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.v[self.off..self.off + self.len]
    }
}

impl<T> std::ops::DerefMut for Aligned<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        &mut self.v[self.off..self.off + self.len]
    }
}
