//! The streaming quantiles are within 0.1% of numpy's exact (linear) quantiles; min/max exact;
//! merging partial statistics equals one pass. Also: v2.0-style `List<Float32>` columns.

use std::sync::Arc;

use arrow_array::{ArrayRef, Float32Array, Int64Array, ListArray, RecordBatch};
use arrow_buffer::OffsetBuffer;
use arrow_schema::{DataType, Field, Schema};
use starvla_data::lerobot::table::{Column, Table};
use starvla_data::mixture::SplitMix64;
use starvla_data::stats::RunningStats;

fn exact_quantile(sorted: &[f64], q: f64) -> f64 {
    let h = (sorted.len() - 1) as f64 * q;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

#[test]
fn quantiles_within_a_tenth_of_a_percent() {
    let mut rng = SplitMix64::new(7);
    let n = 200_000;
    // Columns: uniform, heavy-tailed, clustered with repeats, tiny magnitudes around zero.
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); 4];
    let mut a = RunningStats::new(4);
    let mut b = RunningStats::new(4);
    let mut all = RunningStats::new(4);
    for i in 0..n {
        let u = rng.next_f64();
        let row = [u * 2.0 - 1.0, (u / (1.0 - u + 1e-9)).ln() * 3.0, (rng.below(5) as f64) * 0.25 - 0.5, (rng.next_f64() - 0.5) * 1e-4];
        for (c, v) in cols.iter_mut().zip(row) {
            c.push(v);
        }
        all.push(&row);
        if i % 3 == 0 { a.push(&row) } else { b.push(&row) }
    }
    a.merge(&b);
    let ka = all.finish(None).unwrap();
    let km = a.finish(None).unwrap();
    for (j, col) in cols.iter_mut().enumerate() {
        col.sort_by(|x, y| x.partial_cmp(y).unwrap());
        assert_eq!(ka.min[j], col[0]);
        assert_eq!(ka.max[j], *col.last().unwrap());
        let mean = col.iter().sum::<f64>() / n as f64;
        assert!((ka.mean[j] - mean).abs() <= 1e-9 * (1.0 + mean.abs()));
        for q in [0.01, 0.1, 0.5, 0.9, 0.99] {
            let e = exact_quantile(col, q);
            let got = all.quantile(q)[j];
            assert!((got - e).abs() <= 1e-3 * e.abs() + 1e-15, "col {j} q{q}: {got} vs exact {e}");
        }
        assert_eq!(ka.q01[j], km.q01[j], "merge equals one pass (col {j})");
        assert!((ka.std[j] - km.std[j]).abs() <= 1e-9 * ka.std[j]);
    }
}

#[test]
fn variable_length_list_columns_read_as_vectors() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("episode_000000.parquet");
    let item = Arc::new(Field::new("item", DataType::Float32, true));
    let values = Float32Array::from(vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    let list = ListArray::new(item.clone(), OffsetBuffer::from_lengths([3, 3]), Arc::new(values), None);
    let schema = Arc::new(Schema::new(vec![Field::new("action", DataType::List(item), true), Field::new("index", DataType::Int64, true)]));
    let cols: Vec<ArrayRef> = vec![Arc::new(list), Arc::new(Int64Array::from(vec![0, 1]))];
    let batch = RecordBatch::try_new(schema.clone(), cols).unwrap();
    let mut w = parquet::arrow::ArrowWriter::try_new(std::fs::File::create(&path).unwrap(), schema, None).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();
    let t = Table::read(&path, None).unwrap();
    assert_eq!(t.columns["action"], Column::Num { dim: 3, values: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0] });
    assert_eq!(t.ints("index", &path).unwrap(), vec![0, 1]);
}
