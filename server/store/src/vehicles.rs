//! Stored vehicles, versioned by name: each upload or identification of a
//! name adds the next version unless its text is the newest version's already.

use super::{Store, StoreResult};
use sqlx::any::AnyRow;
use sqlx::{FromRow, Row};

/// One stored version of a vehicle.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleRow {
    pub id: i64,
    pub name: String,
    pub version: i64,
    /// Content hash of the TOML text.
    pub hash: String,
    pub source: String,
    /// Path of the stored file, relative to the data folder.
    pub file: String,
    /// `uploaded` or `identified`.
    pub origin: String,
    pub provenance_json: Option<String>,
    pub created_at: i64,
}

/// What a new version carries (the store numbers it).
#[derive(Clone, Debug)]
pub struct NewVehicle {
    pub name: String,
    pub hash: String,
    pub source: String,
    /// Path of the stored file, relative to the data folder.
    pub file: String,
    pub origin: String,
    pub provenance_json: Option<String>,
    pub created_at: i64,
}

impl FromRow<'_, AnyRow> for VehicleRow {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(Self {
            id: r.try_get("id")?,
            name: r.try_get("name")?,
            version: r.try_get("version")?,
            hash: r.try_get("hash")?,
            source: r.try_get("source")?,
            file: r.try_get("file")?,
            origin: r.try_get("origin")?,
            provenance_json: r.try_get("provenance_json")?,
            created_at: r.try_get("created_at")?,
        })
    }
}

const COLUMNS: &str =
    "SELECT id, name, version, hash, source, file, origin, provenance_json, created_at FROM vehicles";

impl Store {
    /// Adds the next version of `v.name`, or returns the newest one when it has the same
    /// text; the bool says whether a version was added.
    pub async fn put_vehicle(&self, v: &NewVehicle) -> StoreResult<(VehicleRow, bool)> {
        let mut tx = self.writer.begin().await?;
        self.lock_versions(&mut tx, "vehicles").await?;
        let newest: Option<VehicleRow> = sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "{COLUMNS} WHERE name = $1 ORDER BY version DESC LIMIT 1"
        )))
        .bind(&v.name)
        .fetch_optional(&mut *tx)
        .await?;
        if let Some(n) = newest.as_ref().filter(|n| n.hash == v.hash) {
            return Ok((n.clone(), false));
        }
        let version = newest.map_or(1, |n| n.version + 1);
        let file = v.file.clone();
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO vehicles (name, version, hash, source, file, origin, provenance_json, created_at) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8) RETURNING id",
        )
        .bind(&v.name)
        .bind(version)
        .bind(&v.hash)
        .bind(&v.source)
        .bind(&file)
        .bind(&v.origin)
        .bind(&v.provenance_json)
        .bind(v.created_at)
        .fetch_one(&mut *tx)
        .await?;
        tx.commit().await?;
        let row = VehicleRow {
            id,
            name: v.name.clone(),
            version,
            hash: v.hash.clone(),
            source: v.source.clone(),
            file,
            origin: v.origin.clone(),
            provenance_json: v.provenance_json.clone(),
            created_at: v.created_at,
        };
        Ok((row, true))
    }

    /// Every stored version, by name then newest version first.
    pub async fn list_vehicles(&self) -> StoreResult<Vec<VehicleRow>> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!("{COLUMNS} ORDER BY name, version DESC")))
            .fetch_all(&self.reader)
            .await?)
    }

    /// A stored vehicle by `name` (newest version) or `name@N` (version N).
    pub async fn vehicle(&self, name: &str) -> StoreResult<Option<VehicleRow>> {
        let (base, version) = match name.rsplit_once('@') {
            Some((b, v)) => match v.parse::<i64>() {
                Ok(n) => (b, Some(n)),
                Err(_) => return Ok(None),
            },
            None => (name, None),
        };
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "{COLUMNS} WHERE name = $1 AND ($2 IS NULL OR version = $2) ORDER BY version DESC LIMIT 1"
        )))
        .bind(base)
        .bind(version)
        .fetch_optional(&self.reader)
        .await?)
    }
}
