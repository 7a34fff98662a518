//! The columns of a run's force record, typed from the model: whose they are (a tool or a
//! constraint), which quantity, which component, in which unit. The CSV header, the Python
//! record, the table and the plot read these; nothing parses column names.
//!
//! Order: `t`, then per tool `<name>_fx,_fy,_fz,_pen` (and, for distance and volume tools,
//! the contact point or overlap centroid `_cx,_cy,_cz`; for volume tools the torque
//! `_tx,_ty,_tz`), then per constraint `<name>_fx,_fy,_fz`.

use crate::model::{ContactKind, Model, ToolSlot};
use crate::stepper::Sample;

/// Whose value a column holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Owner {
    /// The sample's time.
    Time,
    /// Tool `i` in scene order.
    Tool(usize),
    /// Constraint `i` in scene order.
    Constraint(usize),
}

/// What a column measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    /// Simulated time, s.
    Time,
    /// Force the object exerts on the tool or the constraint's support, N.
    Force,
    /// The tool's penetration: depth (m) or, for a volume tool, overlap volume (m^3).
    Penetration,
    /// The contact point or overlap centroid, m (NaN without contact).
    ContactPoint,
    /// Torque on a volume tool about its centre, N*m.
    Torque,
}

/// One column of the record.
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    /// Whose value it is.
    pub owner: Owner,
    /// The owner's name in the scene (`t` for the time).
    pub owner_name: String,
    /// What it measures.
    pub quantity: Quantity,
    /// The vector component (0 x, 1 y, 2 z), `None` for a scalar.
    pub component: Option<usize>,
    /// Its unit: `s`, `N`, `m`, `m^3` or `N*m`.
    pub unit: &'static str,
}

impl Column {
    /// The CSV header name: `t`, `<name>_fx`, `<name>_pen`, `<name>_cy`, ...
    pub fn name(&self) -> String {
        let letter = |prefix: char| {
            let axis = ['x', 'y', 'z'][self.component.unwrap_or(0)];
            format!("{}_{prefix}{axis}", self.owner_name)
        };
        match self.quantity {
            Quantity::Time => "t".into(),
            Quantity::Force => letter('f'),
            Quantity::Penetration => format!("{}_pen", self.owner_name),
            Quantity::ContactPoint => letter('c'),
            Quantity::Torque => letter('t'),
        }
    }

    /// This column's value in `s`.
    pub fn value(&self, s: &Sample) -> f64 {
        let c = self.component.unwrap_or(0);
        match (self.owner, self.quantity) {
            (Owner::Time, _) | (_, Quantity::Time) => s.time_s,
            (Owner::Tool(i), Quantity::Force) => s.tool_force_n[i][c],
            (Owner::Tool(i), Quantity::Penetration) => s.tool_penetration[i],
            (Owner::Tool(i), Quantity::ContactPoint) => s
                .tool_point_m
                .get(i)
                .copied()
                .flatten()
                .map_or(f64::NAN, |p| p[c]),
            (Owner::Tool(i), Quantity::Torque) => s.tool_torque_n_m.get(i).map_or(0.0, |t| t[c]),
            (Owner::Constraint(i), _) => s.constraint_force_n[i][c],
        }
    }
}

/// The record's columns for `model`'s tools and constraints.
pub fn columns(model: &Model) -> Vec<Column> {
    let mut cols = vec![Column {
        owner: Owner::Time,
        owner_name: "t".into(),
        quantity: Quantity::Time,
        component: None,
        unit: "s",
    }];
    let vector = |cols: &mut Vec<Column>, owner, name: &str, quantity, unit| {
        for c in 0..3 {
            cols.push(Column {
                owner,
                owner_name: name.to_string(),
                quantity,
                component: Some(c),
                unit,
            });
        }
    };
    for (i, name) in model.tool_names().into_iter().enumerate() {
        let kind = match model.tool_slots[i] {
            ToolSlot::Plate(_) => None,
            ToolSlot::Contact(k) => Some(&model.contact_tools[k].kind),
        };
        let volume = matches!(kind, Some(ContactKind::Volume(_)));
        let owner = Owner::Tool(i);
        vector(&mut cols, owner, name, Quantity::Force, "N");
        cols.push(Column {
            owner,
            owner_name: name.to_string(),
            quantity: Quantity::Penetration,
            component: None,
            unit: if volume { "m^3" } else { "m" },
        });
        if kind.is_some() {
            vector(&mut cols, owner, name, Quantity::ContactPoint, "m");
        }
        if volume {
            vector(&mut cols, owner, name, Quantity::Torque, "N*m");
        }
    }
    for (i, c) in model.constraints.iter().enumerate() {
        vector(
            &mut cols,
            Owner::Constraint(i),
            &c.name,
            Quantity::Force,
            "N",
        );
    }
    cols
}

/// The header names of `cols`, in order.
pub fn names(cols: &[Column]) -> Vec<String> {
    cols.iter().map(Column::name).collect()
}

/// `s`'s values in `cols`' order into `row` (cleared first).
pub fn fill_row(cols: &[Column], s: &Sample, row: &mut Vec<f64>) {
    row.clear();
    row.extend(cols.iter().map(|c| c.value(s)));
}

/// The first column (the x component) of each force in the record, with its owner's name:
/// the y and z components follow it.
pub fn force_groups(cols: &[Column]) -> Vec<(String, usize)> {
    cols.iter()
        .enumerate()
        .filter(|(_, c)| c.quantity == Quantity::Force && c.component == Some(0))
        .map(|(i, c)| (c.owner_name.clone(), i))
        .collect()
}
