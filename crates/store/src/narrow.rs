//! Other writers' spellings of Tessera's column types, read as Tessera's own.
//!
//! Parquet stores a string as `BYTE_ARRAY` and a list as a `LIST` group whatever the writer's
//! Arrow type; the Arrow schema a writer embeds only hints which in-memory layout to use.
//! Polars hints `large_string` and `large_list`, newer tools `string_view`. These are the
//! same values with 64-bit offsets or a view layout, so a reader of Tessera's tables converts
//! them to the `utf8` and `list<T>` the table specs name (`schemas/`) instead of refusing
//! the file. Nothing else is converted: a column of another type is still an error for the
//! reader that checks it.

use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::{Array, ArrayRef, ListArray, RecordBatch, StringArray};
use arrow_buffer::OffsetBuffer;
use arrow_schema::{ArrowError, DataType, Field, Schema};

/// The type Tessera reads `dt` as: strings as `Utf8`, lists as `List`, recursively.
fn narrow_type(dt: &DataType) -> DataType {
    match dt {
        DataType::LargeUtf8 | DataType::Utf8View => DataType::Utf8,
        DataType::List(f) | DataType::LargeList(f) => DataType::List(Arc::new(narrow_field(f))),
        other => other.clone(),
    }
}

fn narrow_field(f: &Field) -> Field {
    f.clone().with_data_type(narrow_type(f.data_type()))
}

/// `a` in the layout of [`narrow_type`].
fn narrow_array(a: &ArrayRef) -> Result<ArrayRef, ArrowError> {
    Ok(match a.data_type() {
        DataType::LargeUtf8 => Arc::new(a.as_string::<i64>().iter().collect::<StringArray>()),
        DataType::Utf8View => Arc::new(a.as_string_view().iter().collect::<StringArray>()),
        DataType::LargeList(f) => {
            let list = a.as_list::<i64>();
            let offsets =
                list.offsets().iter().map(|&o| i32::try_from(o)).collect::<Result<Vec<i32>, _>>().map_err(
                    |_| ArrowError::InvalidArgumentError("a list column over 2 GiB of items".into()),
                )?;
            let values = narrow_array(list.values())?;
            let field = Arc::new(narrow_field(f));
            Arc::new(ListArray::try_new(
                field,
                OffsetBuffer::new(offsets.into()),
                values,
                list.nulls().cloned(),
            )?)
        }
        DataType::List(f) if narrow_type(f.data_type()) != *f.data_type() => {
            let list = a.as_list::<i32>();
            let values = narrow_array(list.values())?;
            let field = Arc::new(narrow_field(f));
            Arc::new(ListArray::try_new(field, list.offsets().clone(), values, list.nulls().cloned())?)
        }
        _ => a.clone(),
    })
}

/// `batch` with every column in the layout Tessera reads (unchanged when it already is).
pub(crate) fn narrow_batch(batch: RecordBatch) -> Result<RecordBatch, ArrowError> {
    let schema = batch.schema();
    if schema.fields().iter().all(|f| narrow_type(f.data_type()) == *f.data_type()) {
        return Ok(batch);
    }
    let fields: Vec<Field> = schema.fields().iter().map(|f| narrow_field(f)).collect();
    let columns = batch.columns().iter().map(narrow_array).collect::<Result<Vec<_>, _>>()?;
    let schema = Arc::new(Schema::new(fields).with_metadata(schema.metadata().clone()));
    RecordBatch::try_new(schema, columns)
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow_array::types::Float32Type;
    use arrow_array::{Float32Array, LargeListArray, LargeStringArray, StringViewArray};

    #[test]
    fn large_and_view_layouts_read_as_the_table_types_with_the_same_values() {
        let strings = LargeStringArray::from(vec![Some("a"), None, Some("ccc")]);
        let views = StringViewArray::from(vec![Some("x"), Some("yy"), None]);
        let lists = LargeListArray::from_iter_primitive::<Float32Type, _, _>(vec![
            Some(vec![Some(1.0), Some(2.5)]),
            None,
            Some(vec![]),
        ]);
        let plain = Float32Array::from(vec![1.0, 2.0, 3.0]);
        let schema = Schema::new(vec![
            Field::new("s", DataType::LargeUtf8, true),
            Field::new("v", DataType::Utf8View, true),
            Field::new("l", lists.data_type().clone(), true),
            Field::new("f", DataType::Float32, false),
        ]);
        let columns: Vec<ArrayRef> =
            vec![Arc::new(strings), Arc::new(views), Arc::new(lists), Arc::new(plain)];
        let batch = RecordBatch::try_new(Arc::new(schema), columns).unwrap();
        let out = narrow_batch(batch).unwrap();
        assert_eq!(
            out.column(0).as_string::<i32>().iter().collect::<Vec<_>>(),
            [Some("a"), None, Some("ccc")]
        );
        assert_eq!(
            out.column(1).as_string::<i32>().iter().collect::<Vec<_>>(),
            [Some("x"), Some("yy"), None]
        );
        let l = out.column(2).as_list::<i32>();
        assert!(matches!(out.schema().field(2).data_type(), DataType::List(_)));
        assert_eq!(l.value(0).as_primitive::<Float32Type>().values().to_vec(), [1.0, 2.5]);
        assert!(l.is_null(1) && l.value(2).is_empty());
        assert_eq!(out.schema().field(3).data_type(), &DataType::Float32);
    }
}
