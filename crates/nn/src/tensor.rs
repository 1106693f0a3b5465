//! Conversions between `f64` slices (the estimators' currency) and Burn tensors (`f32`).

use burn::tensor::{Device, Tensor, TensorData};

use crate::error::NnError;

/// A `[rows, cols]` tensor from row-major `f64` values.
pub fn matrix(values: &[f64], rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    assert_eq!(
        values.len(),
        rows * cols,
        "matrix: {} values for {rows}x{cols}",
        values.len()
    );
    let data: Vec<f32> = values.iter().map(|&v| v as f32).collect();
    Tensor::from_data(TensorData::new(data, [rows, cols]), device)
}

/// A rank-1 tensor from `f64` values.
pub fn vector(values: &[f64], device: &Device) -> Tensor<1> {
    let data: Vec<f32> = values.iter().map(|&v| v as f32).collect();
    Tensor::from_data(TensorData::new(data, [values.len()]), device)
}

/// The values of a tensor as `f64`, checked finite.
pub fn to_f64<const D: usize>(tensor: Tensor<D>, what: &str) -> Result<Vec<f64>, NnError> {
    let values: Vec<f64> = tensor
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| NnError::NonFinite(format!("{what}: {e:?}")))?
        .into_iter()
        .map(f64::from)
        .collect();
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(NnError::NonFinite(format!("{what}[{i}] = {}", values[i])));
    }
    Ok(values)
}
